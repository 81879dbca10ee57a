#!/usr/bin/env python3
"""Seed the cargo-fuzz corpora from the capture fixtures (used by scripts/fuzz.sh).

capture_reader: every fixture file as it is, plus its first 4 KiB (short inputs mutate faster).
stream_decoder: per fixture, the module->host byte stream (first byte = chunk-size seed, see
fuzz_targets/stream_decoder.rs) cut into 2 KiB windows, and each frame (0xFF..CRC) it holds alone.
"""
import pathlib
import struct
import sys

fixtures, cap_dir, dec_dir = (pathlib.Path(a) for a in sys.argv[1:4])
cap_dir.mkdir(parents=True, exist_ok=True)
dec_dir.mkdir(parents=True, exist_ok=True)
n_cap = n_dec = 0
for f in sorted(fixtures.glob("*.bin")):
    data = f.read_bytes()
    (cap_dir / f.name).write_bytes(data)
    (cap_dir / (f.stem + ".head")).write_bytes(data[:4096])
    n_cap += 2
    assert data[:8] == b"M6ECAP01", f
    (hlen,) = struct.unpack_from("<I", data, 8)
    pos = 12 + hlen
    stream = bytearray()
    while pos + 11 <= len(data):
        _t, d, n = struct.unpack_from("<QBH", data, pos)
        pos += 11
        if d == 1:
            stream += data[pos : pos + n]
        pos += n
    for i in range(0, len(stream), 2048):
        (dec_dir / f"{f.stem}.w{i // 2048:04}").write_bytes(bytes([i % 97]) + stream[i : i + 2048])
        n_dec += 1
    # Single frames: module->host LEN counts data bytes; frame = FF LEN OPC(1) STATUS(2) data CRC(2).
    i = seen = 0
    while i + 1 < len(stream) and seen < 200:
        if stream[i] == 0xFF:
            total = stream[i + 1] + 7
            (dec_dir / f"{f.stem}.f{seen:03}").write_bytes(b"\x00" + stream[i : i + total])
            n_dec += 1
            seen += 1
            i += total
        else:
            i += 1
print(f"seeded {n_cap} capture_reader inputs, {n_dec} stream_decoder inputs")
