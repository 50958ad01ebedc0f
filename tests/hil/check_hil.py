#!/usr/bin/python3
"""Asserts the metrics the HIL guest (ilvs_hil_guest.sh) printed over the serial console.
Usage: check_hil.py SERIAL.log [IN_PROCESS_QUICK.md]
The second file is `ilvs-experiments --quick` run in-process on the host: the table the VM's run
over vcan must reproduce.
Prints each check and a summary (latency, overruns, errors); exits 1 if any check fails."""
import re
import sys


def rows_of(lines):
    return [l for l in lines if l.startswith("| plain VS") or l.startswith("| ILVS")]


def parse(path):
    results = {"rows": []}
    for line in open(path, errors="replace"):
        line = line.strip().replace("\r", "")
        if line.startswith("HIL-ROW "):
            results["rows"].append(line[len("HIL-ROW "):])
        if not line.startswith("HIL-RESULT "):
            continue
        name, _, rest = line[len("HIL-RESULT "):].partition(" ")
        values = {}
        for key, value in re.findall(r"(\w+)=(\S*)", rest):
            values.setdefault(key, value)  # the first of a repeated key (sim and firmware both say rc)
        results[name] = values
    return results


def main():
    results = parse(sys.argv[1])
    failures = []

    def get(name, key, cast=float):
        try:
            return cast(results[name][key])
        except (KeyError, ValueError):
            return None

    def check(what, ok, detail):
        print("%-4s %s: %s" % ("ok" if ok else "FAIL", what, detail))
        if not ok:
            failures.append(what)

    def expect(name, key, predicate, text, cast=float):
        value = get(name, key, cast)
        check("%s.%s %s" % (name, key, text), value is not None and predicate(value), "%s" % value)

    # 1. SocketCAN unit tests run for real here: no skips.
    expect("socketcan_tests", "rc", lambda v: v == 0, "== 0")
    expect("socketcan_tests", "skipped", lambda v: v == 0, "== 0 (they run, here)")
    expect("socketcan_tests", "passed", lambda v: v >= 6, ">= 6")
    # 2. Lockstep over vcan0 gives exactly the in-process commands, and the firmware log replays.
    expect("loopback", "rc", lambda v: v == 0, "== 0")
    expect("sync_run", "rc", lambda v: v == 0, "== 0")
    expect("sync_run", "steps_without_reply", lambda v: v == 0, "== 0")
    expect("sync_run", "host_rejected", lambda v: v == 0, "== 0")
    expect("sync_run", "fw_rejected", lambda v: v == 0, "== 0 (no valid frame rejected)")
    expect("sync_compare", "rc", lambda v: v == 0, "== 0")
    expect("sync_compare", "steps", lambda v: v == 5000, "== 5000")
    expect("sync_compare", "max_twist_diff", lambda v: v == 0, "== 0 (vcan = in-process, command for command)")
    expect("sync_compare", "steps_differ", lambda v: v == 0, "== 0")
    expect("sync_replay", "rc", lambda v: v == 0, "== 0")
    expect("sync_replay", "steps", lambda v: v >= 5000, ">= 5000")
    expect("sync_replay", "mismatches", lambda v: v == 0, "== 0")
    # 3. Free-running at 500 Hz, foreign traffic on the bus.
    expect("free_run", "rc", lambda v: v == 0, "== 0")
    expect("free_run", "steady_px", lambda v: v < 1.0, "< 1 px (converged and tracking)")
    expect("free_run", "final_state", lambda v: v == "servoing", "== servoing", str)
    expect("free_run", "host_rejected", lambda v: v == 0, "== 0")
    expect("free_run", "link_losses", lambda v: v == 0, "== 0")
    expect("free_firmware", "rejected", lambda v: v == 0, "== 0 (no valid frame rejected)")
    expect("free_firmware", "kernel_drops", lambda v: v == 0, "== 0")
    expect("free_firmware", "tx_dropped", lambda v: v == 0, "== 0")
    steps = get("free_firmware", "steps") or 0
    expect("free_firmware", "steps", lambda v: v >= 4500, ">= 4500 (10 s at 500 Hz)")
    expect("free_firmware", "overruns", lambda v: v <= max(10, steps / 100), "<= max(10, 1 % of steps)")
    expect("latency_firmware", "latency_samples", lambda v: v >= 100, ">= 100 feature sets timed")
    expect("latency_firmware", "rejected", lambda v: v == 0, "== 0")
    expect("free_firmware", "final_state", lambda v: v in ("safe-stop", "waiting-for-features"), "at rest after SIGTERM", str)
    expect("bus", "foreign_frames", lambda v: v >= 1000, ">= 1000 (cangen really ran)")
    expect("free_replay", "rc", lambda v: v == 0, "== 0")
    expect("free_replay", "mismatches", lambda v: v == 0, "== 0")
    # 4. Communication loss.
    expect("loss", "rc", lambda v: v == 0, "== 0")
    expect("loss", "link_losses", lambda v: v >= 1, ">= 1")
    expect("loss", "moving_steps_after_loss", lambda v: v == 0, "== 0 (the robot stopped)")
    # 5. The main job's option: experiments with firmware processes over vcan0.
    expect("experiments", "rc_vcan", lambda v: v == 0, "== 0 (headline ordering holds)")
    expect("experiments", "rows", lambda v: v == 4, "== 4")
    # 6. Faults over vcan: through ilvs-fault-proxy, a firmware restart, a host restart. Every
    # command the host got is finite and within the Panda's Cartesian limits (1.7 m/s, 2.5 rad/s).
    for run in ("faults_run", "firmware_restart", "host_restart"):
        expect(run, "rc", lambda v: v == 0, "== 0")
        expect(run, "non_finite", lambda v: v == 0, "== 0 (every commanded value finite)")
        expect(run, "max_v", lambda v: v <= 1.7, "<= 1.7 m/s")
        expect(run, "max_w", lambda v: v <= 2.5, "<= 2.5 rad/s")
        expect(run, "final_state", lambda v: v == "servoing", "== servoing (servoing resumed)", str)
    expect("faults_proxy", "to_firmware_dropped", lambda v: v > 0, "> 0 (the faults really ran)")
    expect("faults_proxy", "to_firmware_corrupted", lambda v: v > 0, "> 0")
    expect("faults_proxy", "to_firmware_replayed", lambda v: v > 0, "> 0")
    expect("faults_proxy", "to_firmware_foreign_valid_crc", lambda v: v > 0, "> 0")
    expect("faults_proxy", "to_host_corrupted", lambda v: v > 0, "> 0")
    expect("faults_proxy", "to_firmware_wrong_dlc", lambda v: v > 0, "> 0")
    expect("faults_firmware", "wrong_dlc", lambda v: v > 0, "> 0 (frames of a wrong length rejected)")
    expect("faults_firmware", "bad_crc", lambda v: v > 0, "> 0 (corrupted and foreign frames rejected by the CRC)")
    expect("faults_firmware", "bad_counter", lambda v: v > 0, "> 0 (replays rejected by the alive counter)")
    expect("faults_run", "host_rejected", lambda v: v > 0, "> 0 (the host rejects corrupted twist frames too)")
    # The faults end 3 s into the 8 s run; stops on the way (a 30 Hz camera's sets lost three in a
    # row) are allowed, a run that has not converged 3 s after them is not.
    expect("faults_run", "steady_px", lambda v: v < 1.0, "< 1 px after the faults (last 2 s)")
    expect("firmware_restart", "re_enables", lambda v: v >= 1, ">= 1 (the host enabled the restarted firmware)")
    expect("firmware_restart_second", "steps", lambda v: v > 0, "> 0 (the restarted firmware ran)")
    # GMR resumes behind a belt at full speed with a few tens of px of error (docs/faults.md):
    # the bound is the tag staying well inside the image.
    expect("firmware_restart", "steady_px", lambda v: v < 40.0, "< 40 px (tracking again)")
    expect("host_restart", "rc_second", lambda v: v == 0, "== 0")
    expect("host_restart", "steady_px", lambda v: v < 1.0, "< 1 px (the new host's run converged)")
    # The slow-motion runs: ilvs_hil_guest.sh repeats one whose simulation stalled (at most three
    # attempts). Each reported its pace; if even the last attempt stalled, its checks above still
    # decide: a firmware that met them under a starved simulation met them.
    paced_runs = ("free_run", "faults_run", "firmware_restart", "host_restart")
    for run in paced_runs:
        expect(run + "_pace", "max_stall_ms", lambda v: v >= 0, "reported (the simulation measured its pace)")
        expect(run + "_pace", "attempts", lambda v: 1 <= v <= 3, "in 1..3")
        stall, limit = get(run + "_pace", "max_stall_ms"), get(run + "_pace", "limit_ms")
        if stall is not None and limit is not None and stall > limit:
            print("note %s: the counted attempt's simulation stalled %.1f ms (limit %.0f ms): the VM was starved"
                  % (run, stall, limit))
    if len(sys.argv) > 2:
        host_rows = rows_of([l.strip() for l in open(sys.argv[2])])
        check("experiments over vcan0 give the in-process table", results["rows"] == host_rows and len(host_rows) == 4,
              "\n    vcan:       %s\n    in-process: %s" % ("\n                ".join(results["rows"]),
                                                            "\n                ".join(host_rows)))

    print("latency (feature set complete -> twist frames sent, kernel timestamps, free-running 500 Hz, "
          "SCHED_FIFO, in the VM): p50 %s us, p99 %s us, max %s us over %s sets (%s overruns in %s steps); "
          "lockstep Sync -> twist: p50 %s us, p99 %s us"
          % (get("latency_firmware", "latency_p50_us", str), get("latency_firmware", "latency_p99_us", str),
             get("latency_firmware", "latency_max_us", str), get("latency_firmware", "latency_samples", str),
             get("latency_firmware", "overruns", str), get("latency_firmware", "steps", str),
             get("sync_firmware", "latency_p50_us", str), get("sync_firmware", "latency_p99_us", str)))
    print("slow-motion run: overruns %s in %s steps; worst step %s us; shutdown ramp %s ms; sim late ticks %s (max %s ms)"
          % (get("free_firmware", "overruns", str), get("free_firmware", "steps", str),
             get("free_firmware", "worst_step_us", str), get("free_firmware", "stop_ramp_ms", str),
             get("free_run", "late_ticks", str), get("free_run", "max_lateness_ms", str)))
    print("faults over vcan: %s stops seen in Status (last at %s s), %s px RMS in the last 2 s, largest command %s m/s"
          % (get("faults_run", "status_stops", str), get("faults_run", "last_status_stop_s", str),
             get("faults_run", "steady_px", str), get("faults_run", "max_v", str)))
    print("simulation pace (largest stall within 100 ms, simulated; per attempt): %s"
          % ", ".join("%s %s ms" % (run, get(run + "_pace", "stalls_ms", str)) for run in paced_runs))
    if failures:
        print("HIL: %d checks FAILED" % len(failures))
        return 1
    print("HIL: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
