#!/usr/bin/python3
"""Provisions the link key slot of a Cortex-M7 image: writes a copy of the ELF with its key slot filled.

    provision_key.py IN.elf OUT.elf                      a random test key and boot seed (timing)
    provision_key.py IN.elf OUT.elf --key-file link.key  the link's key (the Linux port's key file
                                                         format: 32 hexadecimal digits), --boot-seed N

The slot (mps2_an500.ld, section .ilvs_key_slot, 32 bytes, erased 0xFF as built): the AES-128 key
(16), the boot seed (8, little endian), the marker "ILK1" (4), the CRC-32 of the 28 bytes before it
(4, little endian); control_main.cpp's readKeySlot reads it. IN.elf is not changed; OUT.elf is
written with mode 0600 (it holds the key), through `arm-none-eabi-objcopy --update-section`.
Nothing of the key is printed. --corrupt writes a slot whose CRC is wrong (for the image's check
that an invalid slot means no key).

A deployment's boot seed must never repeat under one key (docs/cross_targets.md): a seed in this
slot is the same at every boot, so a deployed port draws its seed from a hardware random number
generator or a boot counter in non-volatile memory; the slot's seed is for the timing image only.
"""
import argparse
import os
import struct
import subprocess
import sys
import tempfile
import zlib

SECTION = ".ilvs_key_slot"
SLOT_BYTES = 32
MARKER = b"ILK1"


def section_size(elf):
    out = subprocess.run(["arm-none-eabi-objdump", "-h", elf], capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[1] == SECTION:
            return int(parts[2], 16)
    return None


def read_key_file(path):
    with open(path, "rb") as f:
        text = f.read()
    if text.endswith(b"\n"):
        text = text[:-1]
    try:
        if len(text) != 32:
            raise ValueError
        return bytes.fromhex(text.decode("ascii"))
    except ValueError:
        sys.exit(f"provision_key: {path}: expected 32 hexadecimal digits (a 16-byte AES-128 key) and at most a newline")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("input")
    parser.add_argument("output")
    parser.add_argument("--key-file", help="the link key (default: a random test key)")
    parser.add_argument("--boot-seed", type=lambda v: int(v, 0), help="the slot's boot seed (default: random)")
    parser.add_argument("--corrupt", action="store_true", help="write a slot whose CRC is wrong")
    args = parser.parse_args()

    size = section_size(args.input)
    if size != SLOT_BYTES:
        sys.exit(f"provision_key: {args.input} has no {SLOT_BYTES}-byte {SECTION} section")
    key = read_key_file(args.key_file) if args.key_file else os.urandom(16)
    seed = args.boot_seed if args.boot_seed is not None else struct.unpack("<Q", os.urandom(8))[0]
    body = key + struct.pack("<Q", seed & 0xFFFFFFFFFFFFFFFF) + MARKER
    crc = zlib.crc32(body) ^ (1 if args.corrupt else 0)  # CRC-32 IEEE, as ilvs::Crc32
    slot = body + struct.pack("<I", crc)
    assert len(slot) == SLOT_BYTES

    with tempfile.TemporaryDirectory() as scratch:  # mode 0700: the slot file is private
        slot_path = os.path.join(scratch, "slot.bin")
        fd = os.open(slot_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(slot)
        old_umask = os.umask(0o077)
        try:
            subprocess.run(["arm-none-eabi-objcopy", f"--update-section={SECTION}={slot_path}", args.input,
                            args.output], check=True)
        finally:
            os.umask(old_umask)
        os.chmod(args.output, 0o600)
        with open(slot_path, "r+b") as f:  # overwrite before the directory goes
            f.write(b"\0" * SLOT_BYTES)
    what = "a corrupted slot" if args.corrupt else ("the key of " + args.key_file if args.key_file else "a random test key")
    print(f"provision_key: {args.output}: {SECTION} written with {what} (key not shown)")


if __name__ == "__main__":
    main()
