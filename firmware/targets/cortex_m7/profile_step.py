#!/usr/bin/python3
"""Where the instructions of one CanNode::step go, per source line, on the Cortex-M7 image.

    profile_step.py build/cortex-m7/bin/ilvs-m7-control.elf [--run all-active] [--top 30]
    profile_step.py build/cortex-m7/bin/ilvs-m7-control.elf --provision --run auth-all-active-free-running

The authenticated runs need a key in the image's key slot: --provision profiles a copy provisioned
with a random test key (provision_key.py), as report.sh times it.

Runs the control image in qemu-system-arm with one instruction per translation block and logs
every executed block (-singlestep -d exec,nochain), so each logged PC is one guest instruction.
Instructions from the entry of CanNode::step to the return into the replay loop are attributed to
the innermost firmware source line of their address (arm-none-eabi-addr2line -i; the preset
builds with -g, which does not change the code). Prints the step count distribution of the
chosen replay run and the per-file and per-line costs of its median and its worst step.
"""
import argparse
import bisect
import collections
import os
import re
import subprocess
import sys
import tempfile

# The order of the replays in control_main.cpp: each is one call of a harness function below.
RUNS = {"default": 1, "cycled": 2, "all-active": 3, "ilvs-plus": 4, "ilvs-plus-all-active": 5,
        "ilvs-plus-on-paper-run": 6, "missing-key": 7, "auth-default-lockstep": 8, "auth-all-active-lockstep": 9,
        "all-active-free-running": 10, "auth-all-active-free-running": 11, "rekey": 12}
# The harness functions that call CanNode::step (a step ends when the PC is back in one of them).
CALLERS = ("(anonymous namespace)::runReplay", "(anonymous namespace)::runHostReplay",
           "(anonymous namespace)::checkMissingKey", "(anonymous namespace)::timeRekey")


def symbols(elf):
    table = []
    out = subprocess.run(["arm-none-eabi-nm", "-S", "-C", "--defined-only", elf], capture_output=True, text=True,
                         check=True).stdout
    for line in out.splitlines():
        parts = line.split(None, 3)
        if len(parts) == 4 and parts[2] in "tTwW":
            table.append((int(parts[0], 16), int(parts[1], 16), parts[3]))
    table.sort()
    return table


def trace_steps(elf, trace_path, run_index):
    """Per step of the chosen replay: a Counter of PCs."""
    table = symbols(elf)
    # runReplay may be there twice (a clone of it specialized for the GMR runs): count both.
    # (Their lambdas, "...::runHostReplay(...)::{lambda...}", are not callers.)
    replays = [(start, start + size) for start, size, name in table
               if name.startswith(tuple(c + "(" for c in CALLERS)) and "{lambda" not in name]
    if not replays:
        sys.exit("profile_step: no runReplay in the image")
    entries = {start for start, _ in replays}
    # The step: control_main.cpp's timedStep (every step's one call site), or CanNode::step where
    # not inlined into it (in any clone).
    step_entries = {start for start, size, name in table
                    if name.startswith(("ilvs::CanNode::step(", "(anonymous namespace)::timedStep("))}
    if not step_entries:
        sys.exit("profile_step: no symbol 'ilvs::CanNode::step' in the image")
    pc_field = re.compile(r"\[[0-9a-f]+/([0-9a-f]+)/")
    run = 0
    steps = []
    current = None
    with open(trace_path) as trace:
        for line in trace:
            match = pc_field.search(line)
            if not match:
                continue
            pc = int(match.group(1), 16)
            if pc in entries:
                run += 1
            if run != run_index:
                continue
            if pc in step_entries and current is None:
                current = collections.Counter()
            if current is not None:
                if any(start <= pc < end for start, end in replays):
                    steps.append(current)
                    current = None
                else:
                    current[pc] += 1
    return steps


def source_lines(elf, pcs):
    """PC -> 'file:line' of the innermost firmware frame (or the function name outside firmware)."""
    addresses = sorted(pcs)
    out = subprocess.run(["arm-none-eabi-addr2line", "-i", "-f", "-C", "-e", elf, "-a"] + [hex(a) for a in addresses],
                         capture_output=True, text=True, check=True).stdout.splitlines()
    where = {}
    current = None
    function = None
    for line in out:
        if line.startswith("0x"):
            current = int(line, 16)
            function = None
            continue
        if current is None:
            continue
        if function is None:  # frames come as (function, file:line) pairs, innermost first
            function = line
            continue
        if "/firmware/" in line and current not in where:
            where[current] = re.sub(r".*/firmware/", "firmware/", line.split(" (")[0])
        function = None
    for pc in addresses:  # library code (memset, expf, ...): its function name
        if pc not in where:
            name = subprocess.run(["arm-none-eabi-addr2line", "-f", "-C", "-e", elf, hex(pc)], capture_output=True,
                                  text=True).stdout.splitlines()
            where[pc] = f"[{(name[0] if name else '?')[:80]}]"
    return where


def report(title, step, where, top):
    by_line = collections.Counter()
    for pc, count in step.items():
        by_line[where[pc]] += count
    by_file = collections.Counter()
    for line, count in by_line.items():
        by_file[line.rsplit(":", 1)[0]] += count
    print(f"\n## {title}: {sum(step.values())} instructions\n")
    print("by file:")
    for name, count in by_file.most_common():
        print(f"  {count:6d}  {name}")
    print(f"by line (top {top}):")
    for name, count in by_line.most_common(top):
        print(f"  {count:6d}  {name}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("elf")
    parser.add_argument("--run", choices=sorted(RUNS), default="all-active", help="which replay's steps")
    parser.add_argument("--top", type=int, default=30, help="lines listed per step")
    parser.add_argument("--provision", action="store_true", help="run a copy with a random test key in its key slot")
    parser.add_argument("--skip", type=int, default=0,
                        help="leave the run's first N calls out of the worst step (e.g. its start, with the host's commands)")
    parser.add_argument("--trace", help="keep QEMU's trace in this file, or read it from there if it exists")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        trace_path = args.trace or os.path.join(scratch, "exec.log")
        if args.trace and os.path.exists(args.trace):
            steps = trace_steps(args.elf, trace_path, RUNS[args.run])
        else:
            steps = run_and_trace(args, scratch, trace_path)
    if not steps:
        sys.exit("profile_step: no CanNode::step seen (is this ilvs-m7-control.elf?)")
    counts = sorted(sum(s.values()) for s in steps)
    print(f"# CanNode::step, {args.run} run: {len(steps)} calls, min {counts[0]}, median {counts[len(counts) // 2]}, "
          f"max {counts[-1]} instructions")
    ordered = sorted(range(len(steps)), key=lambda i: sum(steps[i].values()))
    largest = ", ".join(f"call {i}: {sum(steps[i].values())}" for i in ordered[::-1][:6])
    print(f"largest: {largest}")
    median_step = steps[ordered[len(ordered) // 2]]
    worst_index = ([i for i in ordered if i >= args.skip] or ordered)[-1]
    worst_step = steps[worst_index]
    where = source_lines(args.elf, set(median_step) | set(worst_step))
    report(f"median step (call {ordered[len(ordered) // 2]})", median_step, where, args.top)
    report(f"worst step (call {worst_index}{f', calls from {args.skip} on' if args.skip else ''})", worst_step, where,
           args.top)


def run_and_trace(args, scratch, trace_path):
    """Runs the image (a provisioned copy with --provision) under QEMU's trace; the chosen run's steps."""
    image = args.elf
    if args.provision:
        image = os.path.join(scratch, "provisioned.elf")
        subprocess.run([sys.executable, os.path.join(os.path.dirname(os.path.abspath(__file__)), "provision_key.py"),
                        args.elf, image], check=True, stdout=subprocess.DEVNULL)
    qemu = ["qemu-system-arm", "-M", "mps2-an500", "-nographic", "-monitor", "none", "-semihosting-config",
            "enable=on,target=native", "-singlestep", "-d", "exec,nochain", "-D", trace_path, "-kernel", image]
    subprocess.run(qemu, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return trace_steps(args.elf, trace_path, RUNS[args.run])

if __name__ == "__main__":
    main()
