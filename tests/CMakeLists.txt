add_subdirectory(protocol)
add_subdirectory(port)
add_subdirectory(firmware)
add_subdirectory(model_export)
add_subdirectory(hostsim)
add_subdirectory(bench)
add_subdirectory(faults)

# Hardware-in-the-loop: a QEMU VM with Debian's kernel and a real vcan0 (tests/hil/, docs/can_link.md).
add_test(NAME hil.vm_selftest COMMAND bash ${PROJECT_SOURCE_DIR}/tests/hil/selftest.sh ${CMAKE_BINARY_DIR})
add_test(NAME hil.vcan_firmware_and_sim COMMAND bash ${PROJECT_SOURCE_DIR}/tests/hil/hil_test.sh ${CMAKE_BINARY_DIR})
set_tests_properties(hil.vm_selftest PROPERTIES TIMEOUT 300 LABELS hil)
set_tests_properties(hil.vcan_firmware_and_sim PROPERTIES TIMEOUT 1500 LABELS hil DEPENDS hil.vm_selftest)
