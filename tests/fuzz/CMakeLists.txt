# libFuzzer harnesses (docs/fuzzing.md): the CAN decoder with the controller behind it, and the
# model, demonstration and scenario loaders. Each is a CTest run of ILVS_FUZZ_SECONDS over a scratch
# copy of its checked-in corpus (tests/fuzz/corpus/<harness>/), plus a replay of that corpus.
# The code under test is compiled here from its sources with coverage instrumentation and
# ASan + UBSan (the product libraries stay as they are); nothing needs Simbody or urdfdom.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "ILVS_BUILD_FUZZERS needs clang++ (libFuzzer); CMAKE_CXX_COMPILER is "
                      "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER}. Use `cmake --preset fuzz` "
                      "(or -DCMAKE_CXX_COMPILER=clang++ in a fresh build directory).")
endif()

include(CheckCXXSourceCompiles)
set(CMAKE_REQUIRED_FLAGS -fsanitize=fuzzer)
set(CMAKE_REQUIRED_LINK_OPTIONS -fsanitize=fuzzer)
check_cxx_source_compiles([[
#include <cstddef>
#include <cstdint>
extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t*, std::size_t) { return 0; }
]] ILVS_HAVE_LIBFUZZER)
unset(CMAKE_REQUIRED_FLAGS)
unset(CMAKE_REQUIRED_LINK_OPTIONS)
if(NOT ILVS_HAVE_LIBFUZZER)
  message(FATAL_ERROR "clang cannot link -fsanitize=fuzzer: install libclang-rt-14-dev (toolchain/install-deps.sh)")
endif()

set(ILVS_FUZZ_SECONDS 30 CACHE STRING "seconds each fuzz.<harness>.run test fuzzes")

find_package(nlohmann_json 3 REQUIRED)
find_package(OpenSSL REQUIRED)  # demonstrations.cpp (SHA-256 of a data file)
find_path(ILVS_TOMLPLUSPLUS_INCLUDE toml++/toml.h REQUIRED)

# Instrumented for coverage and checked by ASan + UBSan; UB aborts so the fuzzer reports it.
# Assertions stay on (-UNDEBUG): they are the code's own misuse checks.
set(_sanitize -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -UNDEBUG)
set(_instrument -fsanitize=fuzzer-no-link ${_sanitize})

set(_src ${PROJECT_SOURCE_DIR})

# The cipher (AES-128, CMAC) as the product builds it: no coverage instrumentation, no sanitizers.
# It has no branch and no memory access that depends on the data, so its coverage tells the fuzzer
# nothing; no comparison in it may lead the fuzzer to a MAC (trace-cmp) that it could not compute
# without the key; and its key schedule under ASan + UBSan took a quarter of an authenticated input's
# time. Its own tests run under ASan + UBSan in the asan preset.
add_library(ilvs_fuzz_cipher STATIC ${_src}/firmware/src/protocol/aes_cmac.cpp)
target_include_directories(ilvs_fuzz_cipher PUBLIC ${_src}/firmware/include)
target_compile_options(ilvs_fuzz_cipher PRIVATE ${ILVS_CORE_FLAGS} -UNDEBUG)

# The firmware core, its CAN protocol with the frame authentication, and the default model (the
# checked-in tables), with the core's own flags (no exceptions, no RTTI).
add_library(ilvs_fuzz_firmware STATIC ${ILVS_CORE_SOURCES} ${_src}/firmware/src/protocol/can_protocol.cpp
                                      ${_src}/firmware/src/protocol/authentication.cpp
                                      ${_src}/firmware/model/default_model.cpp)
target_include_directories(ilvs_fuzz_firmware PUBLIC ${_src}/firmware/include ${_src}/firmware)
target_link_libraries(ilvs_fuzz_firmware PUBLIC Eigen3::Eigen ilvs_fuzz_cipher)
target_compile_definitions(ilvs_fuzz_firmware PUBLIC EIGEN_MAX_STATIC_ALIGN_BYTES=0)
target_compile_options(ilvs_fuzz_firmware PRIVATE ${ILVS_CORE_FLAGS} ${_instrument})

# model_export's loaders and `compile`, and the table generator behind it.
add_library(ilvs_fuzz_model_export STATIC
  ${_src}/model_export/src/demonstrations.cpp
  ${_src}/model_export/src/training_set.cpp
  ${_src}/model_export/src/model_file.cpp
  ${_src}/model_export/src/compile.cpp
  ${_src}/firmware/tools/model_codegen/model_codegen.cpp
)
target_include_directories(ilvs_fuzz_model_export PUBLIC ${_src}/model_export/src ${_src}/firmware/tools/model_codegen)
target_link_libraries(ilvs_fuzz_model_export PUBLIC ilvs_fuzz_firmware nlohmann_json::nlohmann_json PRIVATE OpenSSL::Crypto)
target_compile_options(ilvs_fuzz_model_export PRIVATE ${_instrument})

# fuzz_<name>: the harness; extra arguments are its sources and libraries.
function(ilvs_fuzzer name)
  cmake_parse_arguments(arg "" "" "SOURCES;LIBRARIES" ${ARGN})
  add_executable(fuzz_${name} fuzz_${name}.cpp ${arg_SOURCES})
  target_link_libraries(fuzz_${name} PRIVATE ${arg_LIBRARIES})
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer ${_sanitize})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer ${_sanitize})
  add_dependencies(ilvs_fuzzers fuzz_${name})

  set(corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  set(dict ${CMAKE_CURRENT_SOURCE_DIR}/${name}.dict)
  if(NOT EXISTS ${dict})
    set(dict "")
  endif()
  file(GLOB seeds CONFIGURE_DEPENDS ${corpus}/*)
  if(NOT seeds)
    message(FATAL_ERROR "tests/fuzz: no seeds in ${corpus}")
  endif()
  # The checked-in seeds, each run once (libFuzzer runs files it is given and exits).
  add_test(NAME fuzz.${name}.corpus COMMAND fuzz_${name} -timeout=10 -rss_limit_mb=2048 ${seeds})
  set_tests_properties(fuzz.${name}.corpus PROPERTIES LABELS "fuzz;fuzz_corpus" TIMEOUT 120)
  # Bounded fuzzing from a scratch copy of the corpus (run_fuzzer.cmake).
  set(work ${CMAKE_CURRENT_BINARY_DIR}/${name})
  add_test(NAME fuzz.${name}.run
           COMMAND ${CMAKE_COMMAND} -DFUZZER=$<TARGET_FILE:fuzz_${name}> -DCORPUS=${corpus} -DWORK=${work}
                   -DSECONDS=${ILVS_FUZZ_SECONDS} -DDICT=${dict} -P ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzzer.cmake)
  math(EXPR timeout "${ILVS_FUZZ_SECONDS} + 120")
  set_tests_properties(fuzz.${name}.run PROPERTIES LABELS "fuzz" TIMEOUT ${timeout})
endfunction()

add_custom_target(ilvs_fuzzers)

ilvs_fuzzer(can_node LIBRARIES ilvs_fuzz_firmware)
ilvs_fuzzer(model_file LIBRARIES ilvs_fuzz_model_export)
ilvs_fuzzer(demonstrations LIBRARIES ilvs_fuzz_model_export)
# The scenario loader alone (scenario.cpp needs only toml++ and the conveyor's header), with toml++
# compiled in header-only so the fuzzer sees its parser's coverage too.
ilvs_fuzzer(scenario SOURCES ${_src}/hostsim/sim/scenario.cpp)
target_include_directories(fuzz_scenario PRIVATE ${_src}/hostsim/sim ${_src}/hostsim/scene ${_src}/firmware/include ${ILVS_TOMLPLUSPLUS_INCLUDE})
target_link_libraries(fuzz_scenario PRIVATE Eigen3::Eigen)
# Two known defects of toml++ 3.3.0 (Debian 12) are left to upstream, so that fuzzing gets past
# them (docs/fuzzing.md): its internal asserts are off as in the shipped library
# (toml_release_asserts.h), and UBSan's `unreachable` check is off here: a stray non-ASCII
# character outside strings and comments reaches TOML_UNREACHABLE in
# is_non_ascii_horizontal_whitespace() (marzer/tomlplusplus#190, #295; fixed upstream by #305).
# scenario.cpp and the harness have no __builtin_unreachable of their own.
target_compile_definitions(fuzz_scenario PRIVATE TOML_HEADER_ONLY=1 TOML_EXCEPTIONS=1)
target_compile_options(fuzz_scenario PRIVATE -include ${CMAKE_CURRENT_SOURCE_DIR}/toml_release_asserts.h
                                             -fno-sanitize=unreachable)

# The CAN seeds come from the project's encoders (make_can_seeds.cpp); rebuilt on demand only.
add_executable(ilvs_fuzz_can_seeds EXCLUDE_FROM_ALL make_can_seeds.cpp ${_src}/firmware/src/protocol/can_protocol.cpp
                                   ${_src}/firmware/src/protocol/authentication.cpp
                                   ${_src}/firmware/src/protocol/aes_cmac.cpp ${_src}/firmware/model/default_model.cpp)
target_include_directories(ilvs_fuzz_can_seeds PRIVATE ${_src}/firmware/include ${_src}/firmware)
target_link_libraries(ilvs_fuzz_can_seeds PRIVATE Eigen3::Eigen)
target_compile_definitions(ilvs_fuzz_can_seeds PRIVATE EIGEN_MAX_STATIC_ALIGN_BYTES=0)
