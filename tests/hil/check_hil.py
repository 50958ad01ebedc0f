#!/usr/bin/python3
"""Judges the metrics the HIL guest (ilvs_hil_guest.sh) printed over the serial console.

Usage: check_hil.py SERIAL.log [--quick IN_PROCESS_QUICK.md] [--stage NAME] [--kind exact|timing]
                    [--notes FILE] [--summary-json]

Every check says what it protects and is of one of two kinds:
- exact: correctness (equal commands, identical replays, nothing non-finite, the robot stopped after
  a loss, rejects counted exactly). The machine's speed never changes the answer.
- timing: a bound that depends on how the run went. Each has a condition, taken from what the run
  itself measured (its simulation's feature gaps, the firmware's longest gap between steps, the
  simulation's stalls), under which it can judge the firmware. When the condition does not hold the
  check is "not judged": it says why, and neither passes nor fails.

--quick is `ilvs-experiments --quick` run in-process on the host: the table the VM's run over vcan
must reproduce. --stage and --kind select checks (default: all). Exit status: 1 if a judged check
failed (or a stage's results are missing); else 77 if a selected timing check could not be judged;
else 0. --notes appends one line per check not judged to FILE; --summary-json prints one line of
JSON with the run's figures and each stage's verdict (tests/hil/trials.sh collects them)."""
import argparse
import json
import re
import sys

STAGES = ("socketcan", "lockstep", "free_run", "latency", "loss", "experiments", "faults", "controllers")
EXACT, TIMING = "exact", "timing"
SKIP_STATUS = 77  # CTest's SKIP_RETURN_CODE for the timing tests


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
        results[name] = values  # a repeated run: its last attempt counts
    return results


def rows_of(lines):
    return [l for l in lines if l.startswith("| plain VS") or l.startswith("| ILVS")]


class Judge:
    def __init__(self, results):
        self.results = results
        self.checks = []  # (stage, kind, verdict, text, detail, protects)

    def get(self, name, key, cast=float):
        try:
            return cast(self.results[name][key])
        except (KeyError, ValueError, TypeError):
            return None

    def add(self, stage, kind, verdict, text, detail, protects):
        self.checks.append((stage, kind, verdict, text, detail, protects))

    def exact(self, stage, name, key, predicate, text, protects, cast=float):
        value = self.get(name, key, cast)
        ok = value is not None and predicate(value)
        self.add(stage, EXACT, "ok" if ok else "FAIL", "%s.%s %s" % (name, key, text), str(value), protects)

    def timing(self, stage, name, key, predicate, text, protects, condition, cast=float):
        """`condition` is (judgeable, why): what the run measured that lets this bound judge it;
        judgeable None: the run did not report it, which fails (a check never passes unseen)."""
        judgeable, why = condition
        value = self.get(name, key, cast)
        if judgeable is None:
            verdict = "FAIL"
        elif not judgeable:
            verdict = "n/j"
        else:
            verdict = "ok" if value is not None and predicate(value) else "FAIL"
        self.add(stage, TIMING, verdict, "%s.%s %s" % (name, key, text), "%s; %s" % (value, why), protects)

    def present(self, stage, *names):
        missing = [n for n in names if n not in self.results]
        if missing:
            self.add(stage, EXACT, "FAIL", "results of %s" % ", ".join(missing), "missing: the stage did not finish",
                     "the stage ran to its end")
        return not missing

    # -- conditions ---------------------------------------------------------------------------
    def fed_to_the_end(self, run):
        """The run's end (last 2 s, final state) can be judged: its simulation fed the firmware within
        the feature timeout for long enough before the end (ilvs_hil_guest.sh, NEEDED_TAIL_S)."""
        tail, needed = self.get(run + "_pace", "fed_tail_s"), self.get(run + "_pace", "needed_tail_s")
        if tail is None or needed is None:
            return None, "the run reported no pace"
        if tail >= needed:
            return True, "fed within the timeout for the last %.1f s (needs %.0f s)" % (tail, needed)
        return False, ("the simulation left the firmware without features beyond its timeout %.2f s before the "
                       "end of the counted attempt (needs %.0f s): the VM was starved" % (tail, needed))

    def firmware_kept_stepping(self, firmware, run):
        gap, timeout = self.get(firmware, "max_step_gap_ms"), self.get(run, "link_timeout_ms")
        if gap is None or timeout is None:
            return None, "no step gap or link timeout reported"
        if gap < timeout:
            return True, "the firmware's longest gap between steps %.1f ms < the host's link timeout %.0f ms" % (gap, timeout)
        return False, ("the firmware's longest gap between steps was %.1f ms >= the host's link timeout %.0f ms: "
                       "the VM did not schedule it" % (gap, timeout))

    def simulation_kept_pace(self, run):
        stall, gaps = self.get(run, "max_stall_ms"), self.get(run, "feature_gaps_over_timeout")
        limit = 50.0  # half the firmware's feature timeout
        if stall is None or gaps is None:
            return None, "no pace reported"
        if stall <= limit and gaps == 0:
            return True, "the simulation kept its pace (largest stall %.1f ms <= %.0f ms, no feature gap over the timeout)" % (stall, limit)
        return False, ("the simulation did not keep its pace (largest stall %.1f ms, %d feature gaps over the timeout): "
                       "the VM was starved, and a starved VM makes the firmware miss periods too" % (stall, gaps))


def losses_checks(j, stage, receiver, run, side):
    """A frame lost on the way in is a loss, not a reject: lost in the receiver's own queue
    (SO_RXQ_OVFL) or in its controller's receive FIFO (an overrun error frame: at least one frame
    each, the driver does not say how many). A loss may cost at most two rejects (the alive
    counter's resynchronisation and one broken pair or set); with no loss every valid frame must be
    accepted. Losses themselves are judged against a budget."""
    if side == "host":  # the host's link counts both kinds as its queue drops (CanBus::receiveQueueDrops)
        name, loss_keys, key_rejected = run, ("host_queue_drops",), "host_rejected"
        received = 2 * (j.get(run, "twists_received") or 0)
    else:
        name, loss_keys, key_rejected = receiver, ("kernel_drops", "controller_overruns"), "rejected"
        received = j.get(receiver, "rx_frames") or 0
    parts = [j.get(name, key) for key in loss_keys]
    drops = None if None in parts else sum(parts)
    losses = " + ".join(loss_keys)
    j.exact(stage, name, key_rejected, lambda v: drops is not None and v <= 2 * drops,
            "<= 2 x (%s) (%s)" % (losses, drops),
            "no valid frame rejected by the %s: only the frames lost on the way in may cost rejects" % side)
    within = drops is not None and drops <= 0.01 * received
    j.add(stage, EXACT, "ok" if within else "FAIL", "%s.%s <= 1 %% of the frames received (%d)" % (name, losses, received),
          str(drops), "the %s's receive path keeps up (loss budget 1 %%)" % side)


def lockstep_checks(j, stage, run, compare, bus):
    """A lockstep run over `bus` against the in-process loopback run: every Sync answered, nothing
    rejected, the same commands step for step."""
    j.exact(stage, run, "rc", lambda v: v == 0, "== 0", "the lockstep run over %s ran" % bus)
    j.exact(stage, run, "steps_without_reply", lambda v: v == 0, "== 0",
            "the firmware answered every Sync (the host waits up to 10 s for each)")
    j.exact(stage, run, "host_rejected", lambda v: v == 0, "== 0", "no valid frame rejected by the host")
    j.exact(stage, run, "fw_rejected", lambda v: v == 0, "== 0", "no valid frame rejected by the firmware")
    j.exact(stage, compare, "rc", lambda v: v == 0, "== 0", "the two runs compare")
    j.exact(stage, compare, "steps", lambda v: v == 5000, "== 5000", "every step compared")
    j.exact(stage, compare, "max_twist_diff", lambda v: v == 0, "== 0",
            "over %s, the in-process commands, command for command" % bus)
    j.exact(stage, compare, "steps_differ", lambda v: v == 0, "== 0", "no step differs")


def judge_all(j, quick_rows):
    g = j.get
    # 1. SocketCAN unit tests on a real kernel.
    if j.present("socketcan", "socketcan_tests"):
        s = "socketcan"
        j.exact(s, "socketcan_tests", "rc", lambda v: v == 0, "== 0", "the SocketCAN port works on a kernel with CAN")
        j.exact(s, "socketcan_tests", "skipped", lambda v: v == 0, "== 0", "they ran here, none skipped")
        j.exact(s, "socketcan_tests", "passed", lambda v: v >= 8, ">= 8", "every SocketCAN test ran")
    # 2. Lockstep over vcan0: exactly the in-process commands.
    if j.present("lockstep", "loopback", "sync_run", "sync_compare", "sync_replay"):
        s = "lockstep"
        j.exact(s, "loopback", "rc", lambda v: v == 0, "== 0", "the in-process reference ran")
        lockstep_checks(j, s, "sync_run", "sync_compare", "vcan0")
        j.exact(s, "sync_replay", "rc", lambda v: v == 0, "== 0", "the firmware's log replays")
        j.exact(s, "sync_replay", "steps", lambda v: v >= 5000, ">= 5000", "the log holds the whole run")
        j.exact(s, "sync_replay", "mismatches", lambda v: v == 0, "== 0", "the core is deterministic on its log")
    # 3. Free-running at 500 Hz (controller time), foreign traffic on the bus.
    if j.present("free_run", "free_run", "free_firmware", "bus", "free_replay", "free_run_pace"):
        s = "free_run"
        j.exact(s, "free_run", "rc", lambda v: v == 0, "== 0", "the simulation ran over vcan0")
        j.exact(s, "free_run", "fw_rc", lambda v: v == 0, "== 0", "the firmware shut down cleanly")
        losses_checks(j, s, "free_firmware", "free_run", "host")
        losses_checks(j, s, "free_firmware", "free_run", "firmware")
        j.exact(s, "free_firmware", "tx_dropped", lambda v: v == 0, "== 0", "vcan never refuses a send: none was lost")
        periods = (g("free_firmware", "elapsed_ms") or 0) * 500 / 1000.0
        j.exact(s, "free_firmware", "steps", lambda v: v + (g("free_firmware", "overruns") or 0) >= periods - 1,
                "+ overruns >= the periods of its run (%.0f)" % periods,
                "every period of the loop either stepped or was counted as missed")
        j.exact(s, "free_firmware", "steps", lambda v: v >= 4500, ">= 4500", "the firmware ran the whole 10 s run")
        j.exact(s, "free_firmware", "final_state", lambda v: v in ("safe-stop", "waiting-for-features"),
                "at rest after SIGTERM", "the shutdown ramps the robot to rest", str)
        j.exact(s, "bus", "foreign_frames", lambda v: v >= 1000, ">= 1000", "cangen's foreign traffic really ran")
        j.exact(s, "free_replay", "rc", lambda v: v == 0, "== 0", "the free-running log replays")
        j.exact(s, "free_replay", "mismatches", lambda v: v == 0, "== 0", "the core is deterministic on its log")
        end = j.fed_to_the_end("free_run")
        j.timing(s, "free_run", "steady_px", lambda v: v < 1.0, "< 1 px", "converged and tracking the belt", end)
        j.timing(s, "free_run", "final_state", lambda v: v == "servoing", "== servoing", "still servoing at the end",
                 end, str)
        j.timing(s, "free_run", "link_losses", lambda v: v == 0, "== 0",
                 "the twist stream never paused for the host's link timeout",
                 j.firmware_kept_stepping("free_firmware", "free_run"))
        steps = g("free_firmware", "steps") or 0
        j.timing(s, "free_firmware", "overruns", lambda v: v <= max(10, steps / 100), "<= max(10, 1 % of steps)",
                 "the loop keeps its period when the machine lets it", j.simulation_kept_pace("free_run"))
    # 4. Latency benchmark: 500 Hz in real time.
    if j.present("latency", "latency_firmware", "latency_run"):
        s = "latency"
        losses_checks(j, s, "latency_firmware", "latency_run", "firmware")
        sets = (g("latency_run", "frames_sent") or 0) / 5  # 4 corners + the authenticator
        j.timing(s, "latency_firmware", "latency_samples", lambda v: v >= sets / 2,
                 ">= half the sets sent (%.0f)" % sets, "the benchmark timed the feature sets it was sent",
                 (True, "two sets are timed as one only if they complete within one 2 ms period"))
    # 5. Communication loss: the robot stops.
    if j.present("loss", "loss"):
        s = "loss"
        j.exact(s, "loss", "rc", lambda v: v == 0, "== 0", "the run went on after the firmware died")
        j.exact(s, "loss", "link_losses", lambda v: v >= 1, ">= 1", "the host noticed the loss")
        j.exact(s, "loss", "moving_steps_after_loss", lambda v: v == 0, "== 0",
                "the robot is commanded to zero after a communication loss")
    # 6. The main job's experiments with firmware processes over vcan0.
    if j.present("experiments", "experiments"):
        s = "experiments"
        j.exact(s, "experiments", "rc_vcan", lambda v: v == 0, "== 0", "the headline ordering holds over vcan0")
        j.exact(s, "experiments", "rows", lambda v: v == 4, "== 4", "every row of experiment 1 came out")
        if quick_rows is not None:
            vcan = j.results["rows"]
            ok = vcan == quick_rows and len(quick_rows) == 4
            j.add(s, EXACT, "ok" if ok else "FAIL", "experiments over vcan0 give the in-process table",
                  "\n    vcan:       %s\n    in-process: %s" % ("\n                ".join(vcan), "\n                ".join(quick_rows)),
                  "firmware processes over vcan0 = the core in-process")
    # 7. Faults over vcan: through ilvs-fault-proxy, a firmware restart, a host restart.
    if j.present("faults", "faults_run", "faults_firmware", "faults_proxy", "faults_run_pace", "firmware_restart",
                 "firmware_restart_second", "firmware_restart_pace", "host_restart", "host_restart_pace"):
        s = "faults"
        for run in ("faults_run", "firmware_restart", "host_restart"):
            j.exact(s, run, "rc", lambda v: v == 0, "== 0", "the run went through")
            j.exact(s, run, "non_finite", lambda v: v == 0, "== 0", "every commanded value is a finite number")
            j.exact(s, run, "max_v", lambda v: v <= 1.7, "<= 1.7 m/s", "the command stays within the Panda's limits")
            j.exact(s, run, "max_w", lambda v: v <= 2.5, "<= 2.5 rad/s", "the command stays within the Panda's limits")
        for key in ("to_firmware_dropped", "to_firmware_corrupted", "to_firmware_replayed", "to_firmware_foreign_valid_crc",
                    "to_host_corrupted", "to_firmware_wrong_dlc"):
            j.exact(s, "faults_proxy", key, lambda v: v > 0, "> 0", "the faults really ran")
        injected = g("faults_proxy", "to_firmware_wrong_dlc")
        j.exact(s, "faults_firmware", "wrong_dlc", lambda v: v == injected and g("faults_firmware", "kernel_drops") == 0,
                "== the frames of a wrong length injected (%s), none lost" % injected,
                "every wrong-length frame rejected and counted, exactly")
        j.exact(s, "faults_firmware", "bad_crc", lambda v: v > 0, "> 0", "corrupted and foreign frames fail the CRC")
        j.exact(s, "faults_firmware", "unauthenticated", lambda v: v > 0, "> 0",
                "replayed frames and the foreign node's valid-CRC ones fail authentication (counted, never used)")
        j.exact(s, "faults_run", "host_rejected", lambda v: v > 0, "> 0", "the host rejects corrupted twist frames too")
        j.exact(s, "firmware_restart", "re_enables", lambda v: v >= 1, ">= 1", "the host enabled the restarted firmware")
        j.exact(s, "firmware_restart_second", "steps", lambda v: v > 0, "> 0", "the restarted firmware ran")
        j.exact(s, "host_restart", "rc_second", lambda v: v == 0, "== 0", "the second host ran")
        # The faults end 3 s into the 8 s run; stops on the way (a 30 Hz camera's sets lost three in a
        # row) are allowed, a run that has not converged after them is not.
        end = j.fed_to_the_end("faults_run")
        j.timing(s, "faults_run", "steady_px", lambda v: v < 1.0, "< 1 px in the last 2 s",
                 "servoing recovers from the faults", end)
        j.timing(s, "faults_run", "final_state", lambda v: v == "servoing", "== servoing", "servoing resumed", end, str)
        # GMR resumes behind a belt at full speed with a few tens of px of error (docs/faults.md):
        # the bound is the tag staying well inside the image.
        end = j.fed_to_the_end("firmware_restart")
        j.timing(s, "firmware_restart", "steady_px", lambda v: v < 40.0, "< 40 px", "tracking again after a restart", end)
        j.timing(s, "firmware_restart", "final_state", lambda v: v == "servoing", "== servoing", "servoing resumed", end, str)
        end = j.fed_to_the_end("host_restart")
        j.timing(s, "host_restart", "steady_px", lambda v: v < 1.0, "< 1 px", "the new host's run converged", end)
        j.timing(s, "host_restart", "final_state", lambda v: v == "servoing", "== servoing", "servoing resumed", end, str)
    judge_controllers(j)


def bus_rates(j):
    """Frames per second per ID heard on can2 in stage 8b, each over its sender's own time: the
    simulation's simulated seconds, the firmware's time since its first twist (its own clock, slow
    motion included; authenticated, it sends twists once it knows the host's nonce)."""
    frames = j.results.get("sja_bus_frames", {})
    sim_s = j.get("sja_free_run", "sim_s")
    twisting_ms = j.get("sja_free_firmware", "twisting_ms")
    rates = {}
    for key, count in frames.items():
        host_sent = key in ("id_061", "id_080", "id_081", "id_088", "id_101", "id_102", "id_103", "id_104", "id_105")
        seconds = sim_s if host_sent else (twisting_ms / 1000.0 if twisting_ms else None)
        if seconds:
            rates[key] = float(count) / seconds
    return rates


def judge_controllers(j):
    """8. The same firmware and simulation on two emulated SJA1000 controllers (can0, can1) on one
    QEMU CAN bus, a third (can2) as listener and as the second sender of the queue test."""
    g = j.get
    if not j.present("controllers", "sja_sync_run", "sja_sync_compare", "sja_free_run", "sja_free_firmware",
                     "sja_free_run_pace", "sja_latency_run", "sja_latency_firmware", "sja_bus_frames", "sja_loss",
                     "sja_flood_run", "sja_flood_firmware"):
        return
    s = "controllers"
    lockstep_checks(j, s, "sja_sync_run", "sja_sync_compare", "the controllers")
    j.exact(s, "sja_sync_run", "bitrate", lambda v: v == 1000000, "== 1000000", "the lockstep ran at 1 Mbit/s")
    j.exact(s, "sja_free_run", "rc", lambda v: v == 0, "== 0", "the simulation ran over can1")
    j.exact(s, "sja_free_run", "fw_rc", lambda v: v == 0, "== 0", "the firmware shut down cleanly")
    j.exact(s, "sja_free_run", "bitrate", lambda v: v == 500000, "== 500000", "the free run ran at 500 kbit/s")
    losses_checks(j, s, "sja_free_firmware", "sja_free_run", "host")
    losses_checks(j, s, "sja_free_firmware", "sja_free_run", "firmware")
    periods = (g("sja_free_firmware", "elapsed_ms") or 0) * 500 / 1000.0
    j.exact(s, "sja_free_firmware", "steps", lambda v: v + (g("sja_free_firmware", "overruns") or 0) >= periods - 1,
            "+ overruns >= the periods of its run (%.0f)" % periods, "every period either stepped or was counted as missed")
    end = j.fed_to_the_end("sja_free_run")
    j.timing(s, "sja_free_run", "steady_px", lambda v: v < 1.0, "< 1 px", "converged and tracking over the controllers", end)
    j.timing(s, "sja_free_run", "final_state", lambda v: v == "servoing", "== servoing", "still servoing at the end", end, str)
    losses_checks(j, s, "sja_latency_firmware", "sja_latency_run", "firmware")
    sets = (g("sja_latency_run", "frames_sent") or 0) / 5
    j.timing(s, "sja_latency_firmware", "latency_samples", lambda v: v >= sets / 2, ">= half the sets sent (%.0f)" % sets,
             "the benchmark timed the feature sets it was sent",
             (True, "two sets are timed as one only if they complete within one 2 ms period"))
    # The bus load: the frames a third controller heard, per second of their sender's own time (the
    # simulation's simulated seconds, the firmware's elapsed seconds in its slowed clock),
    # each stream within 10 % of its default rate (docs/protocol.md, "Bus load").
    rates = bus_rates(j)
    # (FirmwareSession is not judged by rate: until the host's nonce is known it goes out every period.)
    for message, key, rate in (("TwistLinear", "id_0C0", 500), ("TwistAngular", "id_0C1", 500),
                               ("TwistAuth", "id_0C2", 500), ("FeatureCorner0", "id_101", 30),
                               ("FeatureCorner3", "id_104", 30), ("FeatureAuth", "id_105", 30),
                               ("HostSession", "id_088", 10), ("Status", "id_200", 10), ("RejectCounters", "id_201", 10)):
        value = rates.get(key)
        ok = value is not None and 0.9 * rate <= value <= 1.1 * rate
        j.add(s, EXACT, "ok" if ok else "FAIL", "sja_bus_frames.%s within 10 %% of %d frames/s" % (key, rate),
              "%s frames/s" % (None if value is None else "%.1f" % value),
              "a third controller hears %s at its default rate" % message)
    j.exact(s, "sja_loss", "rc", lambda v: v == 0, "== 0", "the run went on after the firmware died")
    j.exact(s, "sja_loss", "link_losses", lambda v: v >= 1, ">= 1", "the host noticed the loss")
    j.exact(s, "sja_loss", "moving_steps_after_loss", lambda v: v == 0, "== 0",
            "the robot is commanded to zero after a communication loss over the controllers")
    j.exact(s, "sja_flood_run", "rc", lambda v: v == 0, "== 0", "the run went through the flood")
    j.exact(s, "sja_flood_firmware", "tx_dropped", lambda v: v > 0, "> 0",
            "the transmit queue filled and the firmware counted the sends it refused (vcan never does)")
    periods = (g("sja_flood_firmware", "elapsed_ms") or 0) * 500 / 1000.0
    j.exact(s, "sja_flood_firmware", "steps", lambda v: v + (g("sja_flood_firmware", "overruns") or 0) >= periods - 1,
            "+ overruns >= the periods of its run (%.0f)" % periods, "a refused send never stops the loop")
    # A send that blocked on the full queue would stop the loop for as long as the flood keeps it full
    # (2 s); a VM that does not schedule the firmware makes gaps too, so the bound is judged only where
    # the same VM, without the flood, let it step without a gap near it (the latency run, stage 8c).
    baseline = g("sja_latency_firmware", "max_step_gap_ms")
    if baseline is None:
        condition = (None, "no step gap reported by the latency run")
    elif baseline < 50:
        condition = (True, "without the flood the firmware's longest gap was %.1f ms" % baseline)
    else:
        condition = (False, "without the flood the firmware's longest gap was already %.1f ms: the VM was starved" % baseline)
    j.timing(s, "sja_flood_firmware", "max_step_gap_ms", lambda v: v < 100, "< 100 ms (the host's link timeout)",
             "the firmware never blocks on a full queue: it kept stepping through the flood", condition)


def summary(j):
    g = lambda name, key: j.get(name, key, str)
    verdicts = {}
    for stage in STAGES:
        mine = [c for c in j.checks if c[0] == stage]
        if not mine:
            verdicts[stage] = "not selected"
        elif any(c[2] == "FAIL" for c in mine):
            verdicts[stage] = "FAIL"
        elif any(c[2] == "n/j" for c in mine):
            verdicts[stage] = "pass, %d not judged" % sum(c[2] == "n/j" for c in mine)
        else:
            verdicts[stage] = "pass"
    return {
        "verdicts": verdicts,
        "stalls_ms": {run: g(run + "_pace", "max_stall_ms") for run in ("free_run", "faults_run", "firmware_restart", "host_restart")},
        "attempts": {run: g(run + "_pace", "tried") for run in ("free_run", "faults_run", "firmware_restart", "host_restart")},
        "free_run_overruns": "%s/%s" % (g("free_firmware", "overruns"), g("free_firmware", "steps")),
        "latency_overruns": "%s/%s" % (g("latency_firmware", "overruns"), g("latency_firmware", "steps")),
        "latency_p50_us": g("latency_firmware", "latency_p50_us"),
        "latency_p99_us": g("latency_firmware", "latency_p99_us"),
        "free_run_steady_px": g("free_run", "steady_px"),
        "faults_steady_px": g("faults_run", "steady_px"),
        "host_rejected": g("free_run", "host_rejected"),
        "host_queue_drops": g("free_run", "host_queue_drops"),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("serial_log")
    parser.add_argument("--quick", help="ilvs-experiments --quick, in-process on the host")
    parser.add_argument("--stage", choices=STAGES)
    parser.add_argument("--kind", choices=(EXACT, TIMING))
    parser.add_argument("--notes", help="append the checks not judged to this file")
    parser.add_argument("--summary-json", action="store_true")
    args = parser.parse_args()

    j = Judge(parse(args.serial_log))
    quick_rows = rows_of([l.strip() for l in open(args.quick)]) if args.quick else None
    judge_all(j, quick_rows)
    selected = [c for c in j.checks if (args.stage is None or c[0] == args.stage) and (args.kind is None or c[1] == args.kind)]
    for stage, kind, verdict, text, detail, protects in selected:
        print("%-4s %-11s %-6s %s: %s  [protects: %s]" % (verdict, stage, kind, text, detail, protects))
    failed = [c for c in selected if c[2] == "FAIL"]
    not_judged = [c for c in selected if c[2] == "n/j"]
    if args.notes and not_judged:
        with open(args.notes, "a") as notes:
            for stage, kind, verdict, text, detail, protects in not_judged:
                notes.write("HIL %s: not judged: %s (%s)\n" % (stage, text, detail.split("; ", 1)[-1]))

    r = j.get
    print("latency (feature set complete -> twist frames sent, kernel timestamps, free-running 500 Hz, SCHED_FIFO, "
          "in the VM): p50 %s us, p99 %s us, max %s us over %s sets (%s overruns in %s steps); lockstep Sync -> twist: "
          "p50 %s us, p99 %s us"
          % tuple(r(n, k, str) for n, k in (("latency_firmware", "latency_p50_us"), ("latency_firmware", "latency_p99_us"),
                                            ("latency_firmware", "latency_max_us"), ("latency_firmware", "latency_samples"),
                                            ("latency_firmware", "overruns"), ("latency_firmware", "steps"),
                                            ("sync_firmware", "latency_p50_us"), ("sync_firmware", "latency_p99_us"))))
    print("on the SJA1000 controllers: latency p50 %s us, p99 %s us over %s sets; queue test: %s sends refused, "
          "longest step gap %s ms; bus load (frames/s): %s"
          % (r("sja_latency_firmware", "latency_p50_us", str), r("sja_latency_firmware", "latency_p99_us", str),
             r("sja_latency_firmware", "latency_samples", str), r("sja_flood_firmware", "tx_dropped", str),
             r("sja_flood_firmware", "max_step_gap_ms", str),
             " ".join("%s=%.1f" % (k, v) for k, v in sorted(bus_rates(j).items()))))
    print("slow-motion run: overruns %s in %s steps; worst step %s us; longest step gap %s ms; sim late ticks %s (max %s ms)"
          % (r("free_firmware", "overruns", str), r("free_firmware", "steps", str), r("free_firmware", "worst_step_us", str),
             r("free_firmware", "max_step_gap_ms", str), r("free_run", "late_ticks", str), r("free_run", "max_lateness_ms", str)))
    print("faults over vcan: %s stops seen in Status (last at %s s), %s px RMS in the last 2 s, largest command %s m/s"
          % (r("faults_run", "status_stops", str), r("faults_run", "last_status_stop_s", str),
             r("faults_run", "steady_px", str), r("faults_run", "max_v", str)))
    print("slow-motion attempts (scale:fed tail s) and largest stalls: %s"
          % ", ".join("%s %s (stall %s ms)" % (run, r(run + "_pace", "tried", str), r(run + "_pace", "max_stall_ms", str))
                      for run in ("free_run", "faults_run", "firmware_restart", "host_restart")))
    if args.summary_json:
        print("HIL-SUMMARY " + json.dumps(summary(j), sort_keys=True))
    print("HIL: %d checks: %d passed, %d FAILED, %d not judged"
          % (len(selected), len(selected) - len(failed) - len(not_judged), len(failed), len(not_judged)))
    for c in not_judged:
        print("HIL: not judged (%s): %s — %s" % (c[0], c[3], c[4].split("; ", 1)[-1]))
    if failed:
        return 1
    return SKIP_STATUS if not_judged and args.kind == TIMING else 0


if __name__ == "__main__":
    sys.exit(main())
