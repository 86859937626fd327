#!/usr/bin/env python3
"""How far each policy tensor of learner checkpoints moved from a reference blob.

For every `policy.*` tensor of the reference learner.safetensors, prints the largest and the
mean absolute difference of each other file's tensor of that name (f32 entries). The
`policy.fc3` rows of log σ_T differ by construction after `capture train --init-log-std`.

    scripts/weight-change.py policies/bc-twist-dart/learner.safetensors \
        runs/rl-dart-lr6-s0/checkpoints/learner/learner.safetensors
"""
import array
import json
import struct
import sys


def tensors(path):
    """The f32 tensors of a safetensors file, by name, as flat arrays."""
    data = open(path, "rb").read()
    (length,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + length])
    out = {}
    for name, spec in header.items():
        if name == "__metadata__" or spec["dtype"] != "F32":
            continue
        start, end = spec["data_offsets"]
        values = array.array("f")
        values.frombytes(data[8 + length + start:8 + length + end])
        if sys.byteorder != "little":
            values.byteswap()
        out[name] = values
    return out


def main(reference, others):
    base = tensors(reference)
    for path in others:
        other = tensors(path)
        print(path)
        for name in sorted(n for n in base if n.startswith("policy.")):
            gaps = [abs(a - b) for a, b in zip(base[name], other[name])]
            print(f"  {name}: largest {max(gaps):.5f}, mean {sum(gaps) / len(gaps):.6f}")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
