#!/usr/bin/python3
"""Where the instructions of one CanNode::step go, per source line, on the Cortex-M7 image.

    profile_step.py build/cortex-m7/bin/ilvs-m7-control.elf [--run all-active] [--top 30]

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

RUNS = {"default": 1, "cycled": 2, "all-active": 3, "ilvs-plus": 4, "ilvs-plus-all-active": 5}  # order of the replays in control_main.cpp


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


def find(table, prefix):
    for start, size, name in table:
        if name.startswith(prefix):
            return start, start + size
    sys.exit(f"profile_step: no symbol {prefix!r} in the image")


def trace_steps(elf, trace_path, run_index):
    """Per step of the chosen replay: a Counter of PCs."""
    table = symbols(elf)
    # runReplay may be there twice (a clone of it specialized for the GMR runs): count both.
    replays = [(start, start + size) for start, size, name in table
               if name.startswith("(anonymous namespace)::runReplay")]
    if not replays:
        sys.exit("profile_step: no runReplay in the image")
    entries = {start for start, _ in replays}
    step_entry = find(table, "ilvs::CanNode::step")[0]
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
            if pc == step_entry:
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
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        trace_path = os.path.join(scratch, "exec.log")
        qemu = ["qemu-system-arm", "-M", "mps2-an500", "-nographic", "-monitor", "none", "-semihosting-config",
                "enable=on,target=native", "-singlestep", "-d", "exec,nochain", "-D", trace_path, "-kernel", args.elf]
        subprocess.run(qemu, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        steps = trace_steps(args.elf, trace_path, RUNS[args.run])
    if not steps:
        sys.exit("profile_step: no CanNode::step seen (is this ilvs-m7-control.elf?)")
    counts = sorted(sum(s.values()) for s in steps)
    print(f"# CanNode::step, {args.run} run: {len(steps)} calls, min {counts[0]}, median {counts[len(counts) // 2]}, "
          f"max {counts[-1]} instructions")
    ordered = sorted(range(len(steps)), key=lambda i: sum(steps[i].values()))
    median_step = steps[ordered[len(ordered) // 2]]
    worst_step = steps[ordered[-1]]
    where = source_lines(args.elf, set(median_step) | set(worst_step))
    report(f"median step (call {ordered[len(ordered) // 2]})", median_step, where, args.top)
    report(f"worst step (call {ordered[-1]})", worst_step, where, args.top)


if __name__ == "__main__":
    main()
