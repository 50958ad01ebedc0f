# CAN protocol tests: the C++ encoders/receivers (GoogleTest) and the DBC cross-check (canmatrix).
include(GoogleTest)

add_executable(test_can_protocol test_can_protocol.cpp)
target_link_libraries(test_can_protocol PRIVATE ilvs::protocol GTest::gtest_main)
gtest_discover_tests(test_can_protocol TEST_PREFIX "protocol.")

add_executable(test_aes_cmac test_aes_cmac.cpp)
target_link_libraries(test_aes_cmac PRIVATE ilvs::protocol GTest::gtest_main)
gtest_discover_tests(test_aes_cmac TEST_PREFIX "protocol.")

# AES-CMAC against OpenSSL's, an independent implementation (Debian's libssl; host builds).
if(ILVS_BUILD_HOST)
  add_executable(test_aes_cmac_openssl test_aes_cmac_openssl.cpp)
  target_link_libraries(test_aes_cmac_openssl PRIVATE ilvs::protocol OpenSSL::Crypto GTest::gtest_main)
  gtest_discover_tests(test_aes_cmac_openssl TEST_PREFIX "protocol.")
endif()

# The DBC cross-check decodes what the C++ encoders produce with an independent DBC reader (host).
if(ILVS_BUILD_HOST)
  add_test(NAME protocol.dbc_canmatrix
           COMMAND ${ILVS_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_dbc.py
                   $<TARGET_FILE:ilvs-can-sample> ${PROJECT_SOURCE_DIR}/docs/ilvs.dbc)
endif()

add_executable(test_authentication test_authentication.cpp)
target_link_libraries(test_authentication PRIVATE ilvs::protocol GTest::gtest_main)
gtest_discover_tests(test_authentication TEST_PREFIX "protocol.")
