add_subdirectory(protocol)
add_subdirectory(firmware)
add_subdirectory(bench)
