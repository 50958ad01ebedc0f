# hostsim tests. Test names start with "hostsim.".
include(GoogleTest)
include(arm_tests.cmake OPTIONAL)
include(camera_tests.cmake OPTIONAL)
