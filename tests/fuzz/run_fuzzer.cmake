# One bounded libFuzzer run (CTest's fuzz.<harness>.run): a fresh scratch copy of the checked-in
# corpus is the first corpus directory, since libFuzzer writes the inputs it finds there; crash,
# leak and timeout inputs go to WORK/artifacts/. libFuzzer exits non-zero on any finding, and so
# does this script. Its last lines give the executions (stat::number_of_executed_units).
#   cmake -DFUZZER=bin/fuzz_x -DCORPUS=tests/fuzz/corpus/x -DWORK=dir -DSECONDS=30 [-DDICT=x.dict] -P run_fuzzer.cmake
foreach(var FUZZER CORPUS WORK SECONDS)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "run_fuzzer.cmake: -D${var}=... is required")
  endif()
endforeach()

file(REMOVE_RECURSE ${WORK}/corpus)
file(MAKE_DIRECTORY ${WORK}/corpus ${WORK}/artifacts)
file(GLOB seeds ${CORPUS}/*)
file(COPY ${seeds} DESTINATION ${WORK}/corpus)

set(args ${WORK}/corpus -max_total_time=${SECONDS} -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
         -artifact_prefix=${WORK}/artifacts/)
if(DICT)
  list(APPEND args -dict=${DICT})
endif()
execute_process(COMMAND ${FUZZER} ${args} WORKING_DIRECTORY ${WORK} RESULT_VARIABLE status)
if(NOT status EQUAL 0)
  message(FATAL_ERROR "${FUZZER} found a problem (exit status ${status}); the input is in ${WORK}/artifacts/")
endif()
