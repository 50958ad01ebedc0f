# ilvs-firmware's command line: errors without SocketCAN, a replay of a lockstep run's log
# (written by ilvs-sim --loopback) that gives the same frames, and a malformed log.
# Invoked as: cmake -DFIRMWARE=... -DSIM=... -DSCENARIO=... -DOUT=... -P firmware_cli.cmake
file(MAKE_DIRECTORY ${OUT})

function(expect_run rc_expected text_expected)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL rc_expected)
    message(FATAL_ERROR "${ARGN}: exit ${rc}, expected ${rc_expected}\n${out}\n${err}")
  endif()
  if(NOT "${out}${err}" MATCHES "${text_expected}")
    message(FATAL_ERROR "${ARGN}: output does not match '${text_expected}':\n${out}\n${err}")
  endif()
  message(STATUS "ok (exit ${rc}): ${out}${err}")
endfunction()

expect_run(2 "give exactly one of" ${FIRMWARE})
expect_run(2 "--rate must be" ${FIRMWARE} --can vcan0 --rate 0)
# Here the kernel has no SocketCAN (or no such interface): a clear error, exit 1.
expect_run(1 "no SocketCAN|nosuchcan7" ${FIRMWARE} --can nosuchcan7)

file(WRITE ${OUT}/broken.log "(1.000000) vcan0 0C0#0011223344556677\n(1.000100) vcan0 0C1#00112233445566ZZ\n")
expect_run(1 "broken.log:2" ${FIRMWARE} --replay ${OUT}/broken.log)

# The link key: a bad key file, --key with --no-auth, a host on SocketCAN without a key.
file(WRITE ${OUT}/short.key "00112233\n")
expect_run(1 "short.key: expected 32 hexadecimal digits" ${FIRMWARE} --can nosuchcan7 --key ${OUT}/short.key)
file(WRITE ${OUT}/notkey.key "0011223344556677889900112233445Z\n")
expect_run(1 "not all hexadecimal" ${FIRMWARE} --can nosuchcan7 --key ${OUT}/notkey.key)
expect_run(2 "exclude each other" ${FIRMWARE} --can nosuchcan7 --key ${OUT}/short.key --no-auth)
expect_run(1 "give the link key file" ${SIM} run ${SCENARIO} --source ideal --duration 1 --can nosuchcan7)

# A lockstep run behind the loopback bus, logged by the host, replayed into the core offline
# (unauthenticated: the authenticated loopback's key is drawn per run and never written).
expect_run(0 "link metrics.*authenticated=1" ${SIM} run ${SCENARIO} --source ideal --duration 1 --loopback)
expect_run(0 "link metrics.*authenticated=0" ${SIM} run ${SCENARIO} --source ideal --duration 2 --loopback --no-auth --can-log ${OUT}/host.log)
expect_run(0 "1000 steps.* 0 mismatches" ${FIRMWARE} --replay ${OUT}/host.log --sync --mode gmr --lambda 2 --no-auth)
expect_run(2 "needs --key and --boot-seed" ${FIRMWARE} --replay ${OUT}/host.log --sync --mode gmr --lambda 2)
# With another gain the commands differ, and the replay says so (the mode is set by the host over the bus).
expect_run(1 "first mismatch" ${FIRMWARE} --replay ${OUT}/host.log --sync --mode gmr --lambda 3 --no-auth)
