#!/usr/bin/python3
"""Cross-check docs/ilvs.dbc against the C++ encoders, with canmatrix as an independent decoder.

Usage: check_dbc.py <path to ilvs-can-sample> <path to ilvs.dbc>

ilvs-can-sample prints one line per encoded frame: `ID_HEX DATA_HEX Signal=value ...`, each value
being what the C++ encoder was given after quantization. For every line this script decodes the
bytes with canmatrix and the DBC, and requires:
  - the frame's ID is in the DBC, the DBC frame is 8 bytes, standard ID, sent by FW or HOST to the other;
  - the DBC frame's signals are exactly the signals the tool printed (same names);
  - every signal's physical value equals the C++ value (integers exactly, scaled values within 1e-9
    relative) and lies within the DBC's [min|max].
  - the authenticated link's byte fields decode as the frame's bytes, independently of the C++ values:
    *_Freshness as bytes 2-3, *_Mac as bytes 4-7 (the CMAC's first 4 bytes in order), *_Nonce as
    bytes 2-7, each little endian.
Over the whole run it requires that every DBC message and signal was exercised, that every signal
(except the CRCs and MACs) reached both its DBC minimum and maximum, that every bit of every MAC was
seen both 0 and 1 (a MAC's value is not chosen by the sender, so its extremes cannot be), that every
value table (VAL_) names exactly the values of its signal's [min|max], and that every frame's
signals are Intel and describe each of the 64 bits exactly once.
Exits non-zero on any failure. A Python without canmatrix is a failure, not a skip.
"""
import decimal
import subprocess
import sys

try:
    import canmatrix
    import canmatrix.formats
except ImportError as error:  # fail loudly: the cross-check must run where it is registered
    sys.stderr.write(
        "check_dbc.py: FAILED: cannot import canmatrix with %s (%s).\n"
        "Install Debian's python3-canmatrix or point ILVS_DEBIAN_PYTHON at a Python that has it.\n"
        % (sys.executable, error))
    sys.exit(2)

RELATIVE_TOLERANCE = 1e-9
NODES = {"FW", "HOST"}
# Signal name suffix -> the frame bytes [first, end) it must decode as (little endian).
BYTE_FIELDS = {"_Freshness": (2, 4), "_Mac": (4, 8), "_Nonce": (2, 8)}


def fail(errors, text):
    errors.append(text)
    if len(errors) <= 50:
        sys.stderr.write("MISMATCH: %s\n" % text)


def check_layout(db, errors):
    for frame in db.frames:
        name = frame.name
        if frame.size != 8:
            fail(errors, "%s: DLC %d, expected 8" % (name, frame.size))
        if frame.arbitration_id.extended or frame.arbitration_id.id > 0x7FF:
            fail(errors, "%s: not a standard 11-bit ID" % name)
        senders = set(frame.transmitters)
        if len(senders) != 1 or not senders <= NODES:
            fail(errors, "%s: transmitters %s, expected exactly one of %s" % (name, sorted(senders), sorted(NODES)))
        receivers = NODES - senders
        owner = [0] * 64
        for signal in frame.signals:
            if not signal.is_little_endian:
                fail(errors, "%s.%s: not Intel byte order" % (name, signal.name))
            if set(signal.receivers) != receivers:
                fail(errors, "%s.%s: receivers %s, expected %s" % (name, signal.name, signal.receivers, sorted(receivers)))
            for bit in range(signal.start_bit, signal.start_bit + signal.size):
                if bit >= 64:
                    fail(errors, "%s.%s: bit %d beyond the frame" % (name, signal.name, bit))
                else:
                    owner[bit] += 1
        for bit, count in enumerate(owner):
            if count != 1:
                fail(errors, "%s: bit %d described by %d signals, expected 1" % (name, bit, count))
        for signal in frame.signals:
            if not signal.values:
                continue
            keys = sorted(int(key) for key in signal.values)
            wanted = list(range(int(signal.min), int(signal.max) + 1))
            if keys != wanted:
                fail(errors, "%s.%s: value table has %s, expected exactly the range [%s|%s]" % (
                    name, signal.name, keys, signal.min, signal.max))


def close(expected, actual):
    if expected == actual:
        return True
    return abs(expected - actual) <= RELATIVE_TOLERANCE * max(abs(expected), abs(actual))


def main(argv):
    if len(argv) != 3:
        sys.stderr.write(__doc__)
        return 2
    tool, dbc_path = argv[1], argv[2]
    db = canmatrix.formats.loadp_flat(dbc_path)
    if db is None or not db.frames:
        sys.stderr.write("check_dbc.py: FAILED: %s did not load as a DBC\n" % dbc_path)
        return 1
    errors = []
    check_layout(db, errors)
    node_names = {ecu.name for ecu in db.ecus}
    if node_names != NODES:
        fail(errors, "DBC nodes %s, expected %s" % (sorted(node_names), sorted(NODES)))

    lines = subprocess.run([tool], check=True, stdout=subprocess.PIPE, universal_newlines=True).stdout.splitlines()
    seen_frames = set()
    seen_values = {}  # (frame name, signal name) -> set of decoded physical values (Decimal)
    seen_raw = {}  # (frame name, signal name) -> [OR of raw values, OR of inverted raw values]
    compared = 0
    for number, line in enumerate(lines, 1):
        fields = line.split()
        if len(fields) < 2:
            fail(errors, "line %d: malformed: %r" % (number, line))
            continue
        can_id = int(fields[0], 16)
        data = bytes.fromhex(fields[1])
        expected = {}
        for item in fields[2:]:
            signal_name, _, value = item.partition("=")
            expected[signal_name] = value
        frame = db.frame_by_id(canmatrix.ArbitrationId(can_id, extended=False))
        if frame is None:
            fail(errors, "line %d: ID 0x%03X is not in the DBC" % (number, can_id))
            continue
        seen_frames.add(frame.name)
        if len(data) != frame.size:
            fail(errors, "line %d: %s has %d bytes, DBC says %d" % (number, frame.name, len(data), frame.size))
            continue
        try:
            decoded = frame.decode(data)
        except Exception as error:  # e.g. a signal beyond the frame: canmatrix cannot unpack it
            fail(errors, "line %d: canmatrix cannot decode %s: %s: %s" % (number, frame.name, type(error).__name__, error))
            continue
        if set(decoded) != set(expected):
            fail(errors, "line %d: %s signals differ: only in DBC %s, only in C++ %s" % (
                number, frame.name, sorted(set(decoded) - set(expected)), sorted(set(expected) - set(decoded))))
        for signal_name, value in decoded.items():
            signal = value.signal
            physical = value.phys_value
            seen_values.setdefault((frame.name, signal_name), set()).add(decimal.Decimal(physical))
            raw = int(value.raw_value) & ((1 << signal.size) - 1)
            ones_zeros = seen_raw.setdefault((frame.name, signal_name), [0, 0])
            ones_zeros[0] |= raw
            ones_zeros[1] |= ~raw & ((1 << signal.size) - 1)
            for suffix, (first, end) in BYTE_FIELDS.items():
                if signal_name.endswith(suffix):
                    from_bytes = int.from_bytes(data[first:end], "little")
                    if int(value.raw_value) != from_bytes:
                        fail(errors, "line %d: %s.%s: DBC decodes raw %s, frame bytes %d-%d (LE) are %d" % (
                            number, frame.name, signal_name, value.raw_value, first, end - 1, from_bytes))
            if signal_name not in expected:
                continue
            text = expected[signal_name]
            integer_signal = signal.factor == 1 and signal.offset == 0
            if integer_signal:
                ok = int(text) == int(physical)
            else:
                ok = close(float(text), float(physical))
            if not ok:
                fail(errors, "line %d: %s.%s: DBC decodes %s, C++ encoded %s" % (
                    number, frame.name, signal_name, physical, text))
            if not (signal.min <= physical <= signal.max):
                fail(errors, "line %d: %s.%s = %s outside the DBC range [%s|%s]" % (
                    number, frame.name, signal_name, physical, signal.min, signal.max))
            compared += 1

    signal_count = 0
    for frame in db.frames:
        if frame.name not in seen_frames:
            fail(errors, "message %s (0x%03X) was never exercised" % (frame.name, frame.arbitration_id.id))
        for signal in frame.signals:
            signal_count += 1
            values = seen_values.get((frame.name, signal.name))
            if not values:
                fail(errors, "signal %s.%s was never exercised" % (frame.name, signal.name))
                continue
            if signal.name.endswith("_CRC"):
                continue  # a checksum's extremes are not chosen by the sender
            if signal.name.endswith("_Mac"):
                # Nor a MAC's (a 32-bit MAC of 0 or 2^32-1 is a 2^-32 chance): each bit 0 and 1 instead.
                ones, zeros = seen_raw[(frame.name, signal.name)]
                full = (1 << signal.size) - 1
                if ones != full or zeros != full:
                    fail(errors, "signal %s.%s: bits never 1: %s, never 0: %s" % (
                        frame.name, signal.name, [b for b in range(signal.size) if not ones >> b & 1],
                        [b for b in range(signal.size) if not zeros >> b & 1]))
                continue
            for bound, label in ((signal.min, "minimum"), (signal.max, "maximum")):
                if decimal.Decimal(bound) not in values:
                    fail(errors, "signal %s.%s never reached its DBC %s %s" % (frame.name, signal.name, label, bound))

    print("check_dbc: %d frames, %d signal values compared; DBC has %d messages, %d signals; %d exercised messages"
          % (len(lines), compared, len(db.frames), signal_count, len(seen_frames)))
    if errors:
        print("check_dbc: FAILED with %d mismatches" % len(errors))
        return 1
    print("check_dbc: OK")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
