"""Convert a published PoseFM / TartanVO PyTorch checkpoint to posefm safetensors (see SPEC.md).

    python3 weights-format/convert.py CHECKPOINT.pth OUT.safetensors [--dtype f32|f16|bf16]
"""

import argparse
import sys
from pathlib import Path

import torch
from safetensors.torch import save_file

from reference import variant_names
from synth import metadata

PREFIXES = ("flowNet.", "poseNet.", "flowPoseNet.")
DTYPES = {"f32": torch.float32, "f16": torch.float16, "bf16": torch.bfloat16}


def load_checkpoint(path):
    """The model state dict of a .pth file: `model_state_dict` if present, else the dict itself."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if isinstance(ckpt, dict) and "model_state_dict" in ckpt:
        ckpt = ckpt["model_state_dict"]
    if not isinstance(ckpt, dict):
        raise ValueError(f"{path}: expected a state dict, got {type(ckpt).__name__}")
    return ckpt


def normalise(state_dict):
    """Strip `module.` prefixes, keep flowNet./poseNet./flowPoseNet. tensors, detect the variant."""
    tensors = {}
    for key, value in state_dict.items():
        while key.startswith("module."):
            key = key[len("module."):]
        if key.startswith(PREFIXES) and torch.is_tensor(value):
            tensors[key] = value
    has_pose = any(k.startswith("poseNet.") for k in tensors)
    has_regression = any(k.startswith("flowPoseNet.") for k in tensors)
    if has_pose == has_regression:
        raise ValueError("cannot detect the variant: need exactly one of poseNet.* / flowPoseNet.*")
    return tensors, "posefm" if has_pose else "tartanvo"


def validate(tensors, variant):
    """Raise a ValueError naming the first missing, unexpected or mis-shaped tensor."""
    expected = variant_names(variant)
    for name, shape in expected.items():
        if name not in tensors:
            raise ValueError(f"missing tensor {name} {shape} ({variant})")
        if tuple(tensors[name].shape) != shape:
            raise ValueError(f"tensor {name}: shape {tuple(tensors[name].shape)}, expected {shape}")
    extra = sorted(set(tensors) - set(expected))
    if extra:
        raise ValueError(f"unexpected tensor {extra[0]} ({len(extra)} unexpected in all)")


def convert(src, dst, dtype="f32"):
    """Convert checkpoint `src` to safetensors `dst`; returns the variant."""
    tensors, variant = normalise(load_checkpoint(src))
    validate(tensors, variant)
    order = variant_names(variant)
    out = {name: tensors[name].detach().to(DTYPES[dtype]).contiguous() for name in order}
    save_file(out, str(dst), metadata(variant, Path(src).name))
    return variant


def main():
    parser = argparse.ArgumentParser(description="Convert a published checkpoint to safetensors.")
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--dtype", choices=tuple(DTYPES), default="f32")
    args = parser.parse_args()
    try:
        variant = convert(args.checkpoint, args.out, args.dtype)
    except ValueError as err:
        sys.exit(f"convert: {args.checkpoint}: {err}")
    print(f"wrote {args.out}: {variant}, {args.dtype}")


if __name__ == "__main__":
    main()
