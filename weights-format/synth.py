"""Deterministic synthetic weights for PoseFM+PWC, reproducible bit for bit (see SPEC.md).

    python3 weights-format/synth.py --seed 7 --variant posefm --out synth.safetensors
    python3 weights-format/synth.py --check     # print reference values for seed 7
"""

import argparse
import math
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file

from reference import variant_names

MASK64 = (1 << 64) - 1
GAMMA = 0x9E3779B97F4A7C15
MIX1 = 0xBF58476D1CE4E5B9
MIX2 = 0x94D049BB133111EB
CHECK_SEED = 7
CHECK_TENSORS = ("flowNet.conv1a.0.weight", "poseNet.emb_map.0.0.bias", "flowNet.upfeat6.weight",
                 "poseNet.layer1.0.downsample.weight", "poseNet.noise_emb.weight",
                 "flowPoseNet.voflow_rot.2.weight")


def fnv1a64(data):
    """FNV-1a 64-bit hash of bytes."""
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & MASK64
    return h


def splitmix64_scalar(state, n):
    """First n outputs of splitmix64 from `state`, plain Python (the definition)."""
    out = []
    for _ in range(n):
        state = (state + GAMMA) & MASK64
        z = state
        z = ((z ^ (z >> 30)) * MIX1) & MASK64
        z = ((z ^ (z >> 27)) * MIX2) & MASK64
        out.append(z ^ (z >> 31))
    return out


def splitmix64(state, n):
    """First n outputs of splitmix64 from `state`, vectorised (output k uses state + (k+1) * GAMMA)."""
    z = np.uint64(state) + np.arange(1, n + 1, dtype=np.uint64) * np.uint64(GAMMA)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(MIX1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(MIX2)
    return z ^ (z >> np.uint64(31))


def uniforms(name, seed, n):
    """n float32 values in [-1, 1) for tensor `name`: ((next >> 40) / 2^24) * 2 - 1."""
    bits = splitmix64((seed & MASK64) ^ fnv1a64(name.encode("utf-8")), n)
    return ((bits >> np.uint64(40)).astype(np.float64) / 2.0 ** 24 * 2.0 - 1.0).astype(np.float32)


def fan_in(name, shape):
    """Fan-in of a weight: Conv2d I*kh*kw, ConvTranspose2d I*4, Linear I."""
    if len(shape) == 2:
        return shape[1]
    if ".deconv" in name or ".upfeat" in name:
        return shape[0] * 4
    return shape[1] * shape[2] * shape[3]


def synth_tensor(name, shape, seed):
    """Synthetic float32 tensor: weights u * sqrt(gain / fan_in), biases u * 0.1."""
    u = uniforms(name, seed, math.prod(shape)).reshape(shape)
    if len(shape) == 1:
        return u * np.float32(0.1)
    gain = 6.0 if name.endswith(".0.weight") else 3.0
    return u * np.float32(math.sqrt(gain / fan_in(name, shape)))


def synth_state_dict(variant, seed):
    """Ordered {name: float32 array} of all tensors of `variant`."""
    return {name: synth_tensor(name, shape, seed) for name, shape in variant_names(variant).items()}


def metadata(variant, source):
    """safetensors metadata of a posefm-weights file."""
    return {"format": "posefm-weights", "format_version": "1", "variant": variant, "source": source}


def check():
    """Print the first 4 values of the check tensors for seed 7, verifying the vectorised RNG."""
    names = {**variant_names("posefm"), **variant_names("tartanvo")}
    for name in CHECK_TENSORS:
        state = CHECK_SEED ^ fnv1a64(name.encode("utf-8"))
        assert splitmix64_scalar(state, 4) == [int(v) for v in splitmix64(state, 4)]
        values = synth_tensor(name, names[name], CHECK_SEED).reshape(-1)[:4]
        print(f"seed {CHECK_SEED} {name}[:4] = " + ", ".join(f"{v:.9g}" for v in values))
        print("    f32 bits: " + ", ".join(f"0x{v:08x}" for v in values.view(np.uint32)))


def main():
    parser = argparse.ArgumentParser(description="Write deterministic synthetic weights.")
    parser.add_argument("--seed", type=int, default=CHECK_SEED)
    parser.add_argument("--variant", choices=("posefm", "tartanvo"), default="posefm")
    parser.add_argument("--out", type=Path, help="output .safetensors file")
    parser.add_argument("--check", action="store_true", help="print the check values for seed 7")
    args = parser.parse_args()
    if args.check or args.out is None:
        check()
    if args.out is not None:
        tensors = synth_state_dict(args.variant, args.seed)
        save_file(tensors, str(args.out), metadata(args.variant, f"synthetic seed {args.seed}"))
        total = sum(t.size for t in tensors.values())
        print(f"wrote {args.out}: {args.variant}, {len(tensors)} tensors, {total} values")


if __name__ == "__main__":
    main()
