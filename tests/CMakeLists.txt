add_subdirectory(protocol)
add_subdirectory(port)
add_subdirectory(firmware)
add_subdirectory(model_export)
add_subdirectory(hostsim)
add_subdirectory(visp)
if(ILVS_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
add_subdirectory(faults)

if(ILVS_BUILD_HIL)
  # Hardware-in-the-loop: a QEMU VM with Debian's kernel and a real vcan0 (tests/hil/, docs/can_link.md).
  add_test(NAME hil.vm_selftest COMMAND bash ${PROJECT_SOURCE_DIR}/tests/hil/selftest.sh ${CMAKE_BINARY_DIR})
  # The VM tests run alone (RUN_SERIAL; the rest of the suite runs two at a time): a loaded host
  # would slow the guest's real-time stages down to where their timing checks are not judged.
  set_tests_properties(hil.vm_selftest PROPERTIES TIMEOUT 300 LABELS hil RUN_SERIAL ON)
  # The same VM on two emulated SJA1000 CAN controllers (QEMU kvaser_pci) instead of vcan.
  add_test(NAME hil.sja1000_selftest COMMAND bash ${PROJECT_SOURCE_DIR}/tests/hil/sja1000_selftest.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(hil.sja1000_selftest PROPERTIES TIMEOUT 400 LABELS hil RUN_SERIAL ON DEPENDS hil.vm_selftest)
  # hil.vm boots the VM once and runs every stage (ilvs_hil_guest.sh); each stage is then judged by a
  # test of its own (check_hil.py): hil.<stage> its exact checks, hil.<stage>.timing its timing
  # bounds, which CTest reports as skipped when the run could not judge them (a starved VM; the
  # reason is in the test's output and in build/host/hil/hil-notes.txt, which tests/run_all.sh prints).
  add_test(NAME hil.vm COMMAND bash ${PROJECT_SOURCE_DIR}/tests/hil/hil_test.sh --vm-only ${CMAKE_BINARY_DIR})
  set_tests_properties(hil.vm PROPERTIES TIMEOUT 3000 LABELS hil DEPENDS hil.vm_selftest FIXTURES_SETUP hil_vm RUN_SERIAL ON)
  set(ilvs_hil_check /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/hil/check_hil.py ${CMAKE_BINARY_DIR}/hil/hil-serial.log
      --quick ${CMAKE_BINARY_DIR}/hil/quick-in-process.md --notes ${CMAKE_BINARY_DIR}/hil/hil-notes.txt)
  foreach(stage socketcan lockstep free_run latency loss experiments faults controllers)
    add_test(NAME hil.${stage} COMMAND ${ilvs_hil_check} --stage ${stage} --kind exact)
    set_tests_properties(hil.${stage} PROPERTIES LABELS hil FIXTURES_REQUIRED hil_vm TIMEOUT 60)
  endforeach()
  foreach(stage free_run latency faults controllers)
    add_test(NAME hil.${stage}.timing COMMAND ${ilvs_hil_check} --stage ${stage} --kind timing)
    set_tests_properties(hil.${stage}.timing PROPERTIES LABELS hil FIXTURES_REQUIRED hil_vm TIMEOUT 60 SKIP_RETURN_CODE 77)
  endforeach()
endif()
