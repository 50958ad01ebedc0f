add_subdirectory(protocol)
add_subdirectory(firmware)
add_subdirectory(model_export)
add_subdirectory(bench)
