"""PyTorch timing of the reference for comparison with `posefm bench` (same day, same machine).

    python3 weights-format/bench_reference.py [--device cpu|cuda] [--pairs N] [--samples M]

Times the batched procedure (one flow forward, one encoder pass, the m samples batched through
the 2 (num_t - 1) vector-field evaluations) in float32 on synthetic weights, and prints ms per
pair and frames per second. Not used by any test.
"""

import argparse
import time

import torch

import reference as ref
from gen_goldens import load_frames
from synth import synth_state_dict


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--precision", choices=["fp32", "tf32"], default="fp32",
                    help="convolutions and matmuls in full FP32, or TF32 on tensor cores")
    args = ap.parse_args()
    dev = torch.device(args.device)
    tf32 = args.precision == "tf32"
    torch.backends.cudnn.allow_tf32 = tf32
    torch.backends.cuda.matmul.allow_tf32 = tf32
    model = ref.build("posefm", synth_state_dict("posefm", 7), dtype=torch.float32).to(dev)
    frames = [ref.preprocess(f)[0].float()[None].to(dev) for f in load_frames()]
    k = ref.intrinsics_layer(320.0, 320.0, 320.0, 240.0, 480, 640).float()[None].to(dev)
    x0 = ref.draw_x0(args.samples, torch.Generator().manual_seed(0), torch.float32).to(dev)

    def pair():
        with torch.no_grad():
            flow = model.flowNet(frames[0], frames[1])
            flow = flow[0] if isinstance(flow, tuple) else flow
            inp = torch.cat([flow, k], 1)
            out = ref.sample_batched(model.poseNet, inp, x0, args.steps)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        return out

    pair()  # warm-up
    times = []
    for _ in range(args.pairs):
        t = time.perf_counter()
        pair()
        times.append(time.perf_counter() - t)
    times.sort()
    ms = 1e3 * times[len(times) // 2]
    name = torch.cuda.get_device_name(dev) if dev.type == "cuda" else f"CPU, {torch.get_num_threads()} threads"
    print(f"PyTorch {torch.__version__} batched procedure on {name}, {args.precision.upper()}: {ms:.1f} ms per pair, {1e3 / ms:.3f} FPS (median of {args.pairs})")


if __name__ == "__main__":
    main()
