#!/bin/bash
# report.sh BUILD_DIR: the Cortex-M7 figures for docs, from the images in BUILD_DIR.
#   - flash and RAM of ilvs-m7-control.elf (recorded test data and timing buffers apart)
#   - stack peaks (painted stack, both images)
#   - the no-allocator check: fails if the control image contains malloc/free/... or stdio
#   - instructions per CanNode::step under QEMU -icount shift=0 (1 ns per instruction: SysTick at 25 MHz
#     resolves 40 instructions) and shift=6 (64 ns per instruction: 1.6 ticks per instruction)
#   - the authenticated link: the control image as built (key slot erased: the node must refuse,
#     kMissingKey), a copy with a corrupted slot (no key either), and a copy provisioned with a random
#     test key (provision_key.py; the key is never printed, the copies are deleted at exit), whose
#     run is the one timed: the authenticated steps and the rekey step beside the unauthenticated ones
# Exit status: non-zero if the allocator check fails, the control image exceeds 64 KiB flash or
# 16 KiB RAM, or an image fails its own checks.
# The budgets (flash ≤ 64 KiB, RAM ≤ 16 KiB, ≤ 5000 instructions per step at K = 11, and in ILVS+ at
# its K = 4; ≤ 7500 per authenticated step) are reported.
set -euo pipefail

dir=${1:?usage: report.sh BUILD_DIR}
control=$dir/ilvs-m7-control.elf
tests=$dir/ilvs-m7-tests.elf
qemu=(qemu-system-arm -M mps2-an500 -nographic -monitor none -semihosting-config enable=on,target=native)
failed=0
scratch=$(mktemp -d)  # the provisioned copies (they hold a key) and the logs
trap 'rm -rf "$scratch"' EXIT

section() {  # section ELF NAME -> size in bytes (0 if absent)
  arm-none-eabi-size -A "$1" | awk -v s="$2" '$1 == s {print $2; found = 1} END {if (!found) print 0}'
}
symbols_size() {  # symbols_size ELF REGEX -> summed size of matching symbols
  local sum=0 address size type name
  while read -r address size type name; do
    [[ -n $name && $name =~ $2 ]] && sum=$((sum + 16#$size))
  done < <(arm-none-eabi-nm -S -C "$1")
  echo $sum
}
budget() {  # budget VALUE LIMIT
  if (($1 <= $2)); then echo "ok, $((100 * $1 / $2))% of $2"; else echo "MISSED by $(($1 - $2)) over $2"; fi
}
run() {  # run LOGFILE ARGS...: QEMU; sets run_status and run_seconds
  local log=$1 start end
  shift
  start=$(date +%s.%N)
  set +e
  "${qemu[@]}" "$@" >"$log" 2>&1
  run_status=$?
  set -e
  end=$(date +%s.%N)
  run_seconds=$(awk -v a="$start" -v b="$end" 'BEGIN {printf "%.2f", b - a}')
}

echo "# Cortex-M7 report ($(arm-none-eabi-gcc -dumpversion), $(qemu-system-arm --version | head -1))"
echo

# Flash: everything loaded (code, read-only data, the .data image) except the recorded test data.
vectors=$(section "$control" .vectors); text=$(section "$control" .text); rodata=$(section "$control" .rodata)
exidx=$(section "$control" .ARM.exidx); extab=$(section "$control" .ARM.extab)
init=$(( $(section "$control" .preinit_array) + $(section "$control" .init_array) + $(section "$control" .fini_array) ))
data=$(section "$control" .data); bss=$(section "$control" .bss); stack=$(section "$control" .stack)
measure=$(section "$control" .measure); replay=$(section "$control" .replay_data)
keyslot=$(section "$control" .ilvs_key_slot)
frames=$(symbols_size "$control" "kSimilarStartFrames|kIlvsPlusSpeedStepFrames")
model=$(symbols_size "$control" "generated::default_model::")
flash=$((vectors + text + rodata + exidx + extab + init + data + keyslot))
ram=$((data + bss + stack))
# The memory budgets of the control image are asserted (sizes are deterministic); the instruction
# counts below are benchmark figures, reported against their budget.
((flash <= 65536 && ram <= 16384)) || failed=1
echo "## ilvs-m7-control.elf memory"
echo
echo "| | bytes | |"
echo "|---|---:|---|"
echo "| flash: code (.vectors + .text) | $((vectors + text)) | |"
echo "| flash: read-only data (.rodata, of which model tables $model) | $((rodata + exidx + extab + init)) | |"
echo "| flash: .data image | $data | |"
echo "| flash: link key slot (.ilvs_key_slot, erased as built) | $keyslot | |"
echo "| **flash total** (recorded frames excluded) | **$flash** | $(budget $flash 65536) |"
echo "| RAM: .data + .bss | $((data + bss)) | |"
echo "| RAM: stack reserve | $stack | |"
echo "| **RAM total** | **$ram** | $(budget $ram 16384) |"
echo "| test data in flash: recorded frames ($frames) + K = 11 timing tables | $replay | not counted |"
echo "| instrumentation RAM: step timing buffer, the simulated host (.measure) | $measure | not counted |"
echo
echo "Largest code and data symbols:"
echo
echo '```'
arm-none-eabi-nm -S --size-sort -C "$control" | grep -vE 'kSimilarStartFrames|kIlvsPlusSpeedStepFrames|kCycledGmr|kAllActiveGmr|g_step_ticks|g_host_' | tail -12 |
  while read -r address size type name; do printf "%7d %s %s\n" $((16#$size)) "$type" "$name"; done
echo '```'
echo

echo "## No allocator, no stdio in ilvs-m7-control.elf"
echo
forbidden='^(malloc|free|calloc|realloc|_malloc_r|_free_r|_calloc_r|_realloc_r|_sbrk|_sbrk_r|__cxa_atexit|printf|puts|fputs|fwrite|__sinit|__sfp)$'
found=$(arm-none-eabi-nm "$control" | awk '{print $NF}' | grep -E "$forbidden" || true)
if [[ -n $found ]]; then
  echo "FAILED: the control image contains: $(echo $found)"
  failed=1
else
  echo "ok: none of malloc/free/calloc/realloc/_sbrk (and their _r forms), __cxa_atexit, printf/puts/fwrite/__sinit"
fi
echo

echo "## Runs under QEMU mps2-an500"
echo
log_tests=$scratch/tests.log; log_control=$scratch/control.log; log_coarse=$scratch/coarse.log
log_plain=$scratch/plain.log; log_erased=$scratch/erased.log; log_corrupt=$scratch/corrupt.log
provisioned=$scratch/control-provisioned.elf; corrupt=$scratch/control-corrupt.elf
/usr/bin/python3 "$(dirname "$0")/provision_key.py" "$control" "$provisioned" >/dev/null
/usr/bin/python3 "$(dirname "$0")/provision_key.py" --corrupt "$control" "$corrupt" >/dev/null
run "$log_tests" -kernel "$tests"; s_tests=$run_status t_tests=$run_seconds
run "$log_erased" -kernel "$control"; s_erased=$run_status t_erased=$run_seconds
run "$log_corrupt" -kernel "$corrupt"; s_corrupt=$run_status
run "$log_plain" -kernel "$provisioned"; s_plain=$run_status t_plain=$run_seconds
run "$log_coarse" -icount shift=0 -kernel "$provisioned"; s_coarse=$run_status
run "$log_control" -icount shift=6 -kernel "$provisioned"; s_control=$run_status t_control=$run_seconds
slot_erased=$(sed -n 's/^ilvs-m7-control: key_slot=\([a-z]*\).*/\1/p' "$log_erased")
slot_corrupt=$(sed -n 's/^ilvs-m7-control: key_slot=\([a-z]*\).*/\1/p' "$log_corrupt")
slot_provisioned=$(sed -n 's/^ilvs-m7-control: key_slot=\([a-z]*\).*/\1/p' "$log_control")
refused_erased=$(grep -c '^ilvs-m7-control: missing_key .*result=pass' "$log_erased" || true)
refused_corrupt=$(grep -c '^ilvs-m7-control: missing_key .*result=pass' "$log_corrupt" || true)
echo "- ilvs-m7-tests.elf: exit $s_tests in ${t_tests} s: $(grep -E '^ilvs-m7-tests: [0-9]+ checks' "$log_tests" || echo '(no summary)')"
echo "- ilvs-m7-control.elf as built: exit $s_erased in ${t_erased} s, key slot ${slot_erased:-?}, the keyless authenticated node refused: $([[ $refused_erased == 1 ]] && echo yes || echo NO)"
echo "- the same with a corrupted key slot (CRC wrong): exit $s_corrupt, key slot ${slot_corrupt:-?}, refused: $([[ $refused_corrupt == 1 ]] && echo yes || echo NO)"
echo "- provisioned with a random test key (timed below): exit $s_plain in ${t_plain} s, key slot ${slot_provisioned:-?}; with -icount shift=0: exit $s_coarse; with -icount shift=6: exit $s_control in ${t_control} s"
((s_tests == 0 && s_erased == 0 && s_corrupt == 0 && s_plain == 0 && s_coarse == 0 && s_control == 0)) || failed=1
[[ $slot_erased == erased && $slot_corrupt == invalid && $slot_provisioned == provisioned ]] || failed=1
((refused_erased == 1 && refused_corrupt == 1)) || failed=1
echo
echo '```'
grep -E '^(replay|gmr|exp|limits|supervisor|model|e2e):' "$log_tests" || true
sed -n 's/^ilvs-m7-control: //p' "$log_control"
echo '```'
echo

peak_tests=$(sed -n 's/.*stack peak \([0-9]*\) bytes.*/\1/p' "$log_tests")
peak_control=$(sed -n 's/.*stack_peak_bytes=\([0-9]*\).*/\1/p' "$log_control")
peak_erased=$(sed -n 's/.*stack_peak_bytes=\([0-9]*\).*/\1/p' "$log_erased")
echo "## Stack (painted at reset, highest use seen)"
echo
echo "- ilvs-m7-control.elf: ${peak_control:-?} of $stack bytes (as built, without the authenticated runs: ${peak_erased:-?})"
echo "- ilvs-m7-tests.elf: ${peak_tests:-?} of $(section "$tests" .stack) bytes (printf and a CanNode on the stack)"
echo

echo "## Instructions per CanNode::step (QEMU -icount: guest instructions, not cycles)"
echo
echo "| model | steps | min | median | max (shift=0, ±40) | max (shift=6, ±1) | budget (max) |"
echo "|---|---:|---:|---:|---:|---:|---|"
pattern='s/.*step_instructions \(K=[0-9]*\) model=\([a-z-]*\) steps=\([0-9]*\) min=\([0-9]*\) median=\([0-9]*\) max=\([0-9]*\).*/\1 \2 \3 \4 \5 \6/p'
while read -r k variant steps min median max && read -r _ _ _ _ _ coarse_max <&3; do
  worst=$((max > coarse_max ? max : coarse_max))
  limit=5000
  [[ $variant == auth-* ]] && limit=7500
  echo "| $k $variant | $steps | $min | $median | $coarse_max | $max | $(budget "$worst" $limit) |"
done < <(sed -n "$pattern" "$log_control") 3< <(sed -n "$pattern" "$log_coarse")
echo
echo "min and median from shift=6. Under -icount shift=N QEMU advances virtual time 2^N ns per guest"
echo "instruction; SysTick counts that time at 25 MHz, so shift=0 counts in steps of 40 instructions and"
echo "shift=6 in steps of 0.625. The budget is judged on the larger of the two maxima."
echo "default: the compiled-in model replaying the paper's recorded run (its twists are checked); K=11 cycled:"
echo "the default components cycled to 11; K=11 all-active: one component 11 times, none ever negligible (the"
echo "GMR's worst case at K = 11); ilvs-plus: CompensationMode::kIlvsPlus with the default model's ILVS+ part"
echo "(its two filters, the trust GMR 12 -> 1 of K components, the fade) replaying ILVS+'s recorded run (its"
echo "twists are checked); ilvs-plus-all-active: its component 0 four times (train-plus's largest K by"
echo "default), none negligible, on the same run; ilvs-plus-on-paper-run: ILVS+ on the paper's recorded run"
echo "(the host's commands held back until it servos). The K=11 rows and those two are timing only."
echo "auth-*: the authenticated link (budget 7500), the paper's recorded run from the host's side, each feature"
echo "set, command and (lockstep) Sync followed by its authenticator, signed by a host-role SessionAuth outside"
echo "the timed step; every twist pair signed, and verified by the host. auth-default-lockstep: its twists are"
echo "checked against the recording; auth-all-active-lockstep: the same twists as K=11 all-active;"
echo "*-free-running: the port's fixed-rate loop, a step per recorded period at its Sync's time, no Sync sent"
echo "(all-active-free-running is its unauthenticated twin: the same twists)."
echo
echo "Worst step by what its period carried (shift=6; authenticated rows: the MACs verified and signed in it):"
echo
echo "| run | a HostCommand (the start: Enable and SetMode, with a feature set) | a feature set, no command | neither |"
echo "|---|---:|---:|---:|"
sed -n 's/^ilvs-m7-control: worst_step_by_period model=\([a-z-]*\) with_command=\([0-9]*\) with_set=\([0-9]*\) neither=\([0-9]*\).*/| \1 | \2 | \3 | \4 |/p' "$log_control"
echo
rekey_fine=$(sed -n 's/^ilvs-m7-control: rekey_step instructions=\([0-9]*\).*/\1/p' "$log_control")
rekey_coarse=$(sed -n 's/^ilvs-m7-control: rekey_step instructions=\([0-9]*\).*/\1/p' "$log_coarse")
echo "## The rekey step (authenticated, free-running, all-active K = 11; QEMU -icount)"
echo
echo "| | shift=0 (±40) | shift=6 (±1) |"
echo "|---|---:|---:|"
echo "| a host Session frame with a new boot nonce (the node redraws its nonce, rekeys 4 groups; a Status step) | ${rekey_coarse:-?} | ${rekey_fine:-?} |"
echo

echo "## Instructions per AES-CMAC (shift=6; one message, the expanded key and subkeys ready)"
echo
echo "| implementation | 16 bytes (1 block) | 32 bytes (2 blocks) | 48 bytes (3 blocks) |"
echo "|---|---:|---:|---:|"
implementation=$(sed -n 's/.*cmac_instructions implementation=\([a-z-]*\) .*/\1/p' "$log_control" | head -1)
row="| ${implementation:-?}"
for bytes in 16 32 48; do
  row="$row | $(sed -n "s/.*cmac_instructions implementation=[a-z-]* bytes=$bytes instructions=\([0-9]*\).*/\1/p" "$log_control")"
done
echo "$row |"
echo

exit $failed
