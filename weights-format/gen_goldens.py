"""Regenerate the golden files of the Rust tests (see SPEC.md, "Golden files").

    python3 weights-format/gen_goldens.py [kernels] [images] [flow] [fmnet] [enlarge] [matrix]

Writes tests/data/frame{0,1}.png and tests/golden/{kernels.safetensors, kernels.json,
flow_448x640.safetensors, fmnet.safetensors, enlarge.json, kitti_size.safetensors,
matrix.safetensors} (only the
named parts; all without arguments). Computation is in float64 on float32 inputs; results are
stored as float32.
"""

import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from safetensors.torch import load_file

import reference as ref
from synth import synth_state_dict

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "golden"
DATA = ROOT / "tests" / "data"
SEED = 7
F64 = torch.float64

CONV_CASES = [  # name, in_c, out_c, h, w, k, stride, pad, dil, act
    ("conv_a", 3, 5, 7, 9, 3, 1, 1, 1, "leaky"),
    ("conv_b", 7, 6, 11, 13, 3, 2, 1, 1, "relu"),
    ("conv_c", 5, 3, 9, 10, 3, 1, 4, 4, "none"),
    ("conv_d", 9, 7, 8, 7, 3, 1, 2, 2, "leaky"),
    ("conv_e", 6, 5, 9, 11, 1, 2, 0, 1, "none"),
    ("conv_f", 13, 10, 12, 17, 3, 2, 1, 1, "relu"),
    ("conv_g", 37, 33, 15, 21, 3, 1, 1, 1, "leaky"),
    ("conv_h", 70, 130, 6, 5, 3, 1, 16, 16, "leaky"),
]
# Shapes that take the engine's stride-1 vec4 fast path (width % 4 == 0, even height), drawn
# after all other cases so those stay unchanged.
CONV_VEC4_CASES = [
    ("conv_i", 19, 13, 12, 16, 3, 1, 1, 1, "leaky"),
    ("conv_j", 21, 9, 10, 8, 3, 1, 2, 2, "none"),
    ("conv_k", 6, 10, 8, 12, 3, 1, 4, 4, "relu"),
    ("conv_l", 5, 7, 6, 8, 3, 1, 8, 8, "none"),
    ("conv_m", 7, 17, 4, 20, 3, 1, 16, 16, "leaky"),
    # Dilations 2 and 3 with heights that let a tile's two rows share input rows (n, p) or not (o).
    ("conv_n", 11, 10, 8, 12, 3, 1, 2, 2, "leaky"),
    ("conv_o", 9, 12, 10, 16, 3, 1, 3, 3, "none"),
    ("conv_p", 6, 9, 12, 8, 3, 1, 3, 3, "relu"),
]
DECONV_CASES = [("deconv_a", 2, 2, 7, 10), ("deconv_b", 37, 2, 5, 6), ("deconv_c", 5, 3, 4, 9)]
CORR_CASES = [("corr_a", 3, 7, 9), ("corr_b", 13, 12, 15), ("corr_c", 1, 3, 4)]
PRE_CASES = [("pre_a", 30, 50), ("pre_b", 20, 23), ("pre_c", 28, 40), ("pre_d", 9, 31),
             ("pre_e", 17, 17)]
# Undistortion while preprocessing: name, h, w, (th, tw), lens (fx, fy, cx, cy), model and its
# coefficients in OpenCV's order, horizontal field of view of the output pinhole (None: the lens's
# own camera matrix). Images at most 256 wide and high, so that a ramp image encodes positions.
# Cases after the first two are drawn after all other cases, so those stay unchanged.
UNDISTORT_CASES = [
    ("undist_a", 30, 50, (28, 40), (38.0, 41.0, 24.3, 14.8), "radial_tangential",
     (-0.28, 0.07, 0.0012, -0.0009, 0.01), None),
    ("undist_b", 20, 23, (28, 40), (21.0, 22.5, 11.2, 9.7), "radial_tangential",
     (0.12, -0.03, -0.002, 0.0015, 0.0), None),
    ("fisheye_a", 60, 80, (48, 64), (50.0, 52.0, 40.3, 29.1), "equidistant",
     (0.1, -0.05, 0.01, -0.002), None),
    ("fisheye_b", 30, 41, (48, 64), (14.0, 14.5, 20.2, 15.1), "equidistant",
     (-0.02, 0.005, -0.001, 0.0003), 100.0),
    ("fisheye_c", 72, 96, (48, 64), (31.0, 30.5, 47.4, 35.8), "equidistant",
     (0.05, -0.01, 0.002, -0.0004), 150.0),
    ("rational_a", 60, 80, (48, 64), (60.0, 61.0, 39.7, 30.2), "rational_polynomial",
     (0.3, -0.1, 0.001, -0.002, 0.02, 0.35, -0.08, 0.015), None),
    ("rational_b", 30, 41, (48, 64), (30.0, 29.0, 20.6, 14.9), "rational_polynomial",
     (-0.2, 0.05, -0.0015, 0.001, -0.004, 0.1, 0.01, -0.002), 90.0),
]
PRE_TARGET = (28, 40)
# Enlargement goldens (item: frames smaller than 448x640): (w, h, seed) of procedural 8-bit
# images whose cv2 enlargement and crop are stored as one FNV-1a digest per crop row.
ENLARGE_CASES = [(1241, 376, 1), (1226, 370, 2), (320, 240, 3), (500, 400, 4)]
# KITTI cameras (calib P2 of sequences 00-02 and 04-10) for the intrinsics layer goldens.
KITTI_LAYERS = [("1241x376", 1241, 376, (718.856, 718.856, 607.1928, 185.2157)),
                ("1226x370", 1226, 370, (707.0912, 707.0912, 601.8873, 183.1104))]
ACTIVATIONS = {"leaky": lambda x: F.leaky_relu(x, 0.1), "relu": F.relu, "none": lambda x: x}


def f32(t):
    """Contiguous float32 numpy copy of a tensor."""
    return np.ascontiguousarray(t.detach().to(torch.float32).numpy())


def save_file(tensors, path, metadata):
    """Write float32 arrays as safetensors with a sorted header, so reruns are byte-identical."""
    header, offset = {"__metadata__": metadata}, 0
    for name in sorted(tensors):
        nbytes = tensors[name].astype("<f4").nbytes
        header[name] = {"dtype": "F32", "shape": list(tensors[name].shape),
                        "data_offsets": [offset, offset + nbytes]}
        offset += nbytes
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as out:
        out.write(len(text).to_bytes(8, "little") + text)
        for name in sorted(tensors):
            out.write(tensors[name].astype("<f4").tobytes())


def randn(gen, *shape, scale=1.0):
    """float32 normal values (scaled in float32), returned as float64."""
    return (torch.randn(*shape, generator=gen) * scale).to(F64)


def uniform(gen, lo, hi, *shape):
    """float32 uniform values in [lo, hi), returned as float64."""
    return (torch.rand(*shape, generator=gen) * (hi - lo) + lo).to(F64)


# --------------------------------------------------------------------------- kernel goldens

def naive_deconv(x, w, b):
    """ConvTranspose2d k4 s2 p1 written as in the spec (cross-check of conv_transpose2d)."""
    cin, h, wd = x.shape
    out = b[:, None, None].repeat(1, 2 * h, 2 * wd)
    for iy in range(h):
        for ix in range(wd):
            for ky in range(4):
                for kx in range(4):
                    y, xx = 2 * iy - 1 + ky, 2 * ix - 1 + kx
                    if 0 <= y < 2 * h and 0 <= xx < 2 * wd:
                        out[:, y, xx] += w[:, :, ky, kx].T @ x[:, iy, ix]
    return out


def naive_corr(a, b, md=ref.MAX_DISP):
    """Correlation written as in the spec, before LeakyReLU (cross-check of reference.correlation)."""
    c, h, w = a.shape
    d = 2 * md + 1
    out = torch.zeros(d * d, h, w, dtype=F64)
    for dy in range(-md, md + 1):
        for dx in range(-md, md + 1):
            for y in range(h):
                for x in range(w):
                    if 0 <= y + dy < h and 0 <= x + dx < w:
                        out[(dy + md) * d + dx + md, y, x] = (a[:, y, x] @ b[:, y + dy, x + dx]) / c
    return out


def warp_b_flow(gen, h, w):
    """Flows for warp_b: exact integer targets (incl. last row/column), fractions, leaving flows."""
    gy, gx = torch.meshgrid(torch.arange(h, dtype=F64), torch.arange(w, dtype=F64), indexing="ij")
    kind = torch.arange(h * w).reshape(h, w) % 5
    tx = torch.randint(0, w, (h, w), generator=gen).to(F64)
    ty = torch.randint(0, h, (h, w), generator=gen).to(F64)
    tx = torch.where((kind == 1) & (gy % 2 == 0), float(w - 1), tx)  # last column, exact
    ty = torch.where((kind == 1) & (gx % 2 == 0), float(h - 1), ty)  # last row (both: corner)
    eighths = torch.randint(-48, 49, (2, h, w), generator=gen).to(F64) / 8
    flow = torch.stack([tx - gx, ty - gy])
    flow = torch.where(kind == 2, eighths, flow)                     # fractional, exact in f32
    leave = torch.stack([torch.where(gx % 2 == 0, -gx - 1.5, w - gx + 0.25),
                         torch.where(gy % 3 == 0, -gy - 0.5, eighths[1])])
    flow = torch.where(kind == 3, leave, flow)                       # outside / partly outside
    return torch.where(kind == 4, uniform(gen, -8, 8, 2, h, w), flow)


def raw_mask(flow):
    """Bilinear validity mask before thresholding (for robustness checks)."""
    ones = torch.ones(1, 1, *flow.shape[1:], dtype=F64)
    h, w = flow.shape[1:]
    gy, gx = torch.meshgrid(torch.arange(h, dtype=F64), torch.arange(w, dtype=F64), indexing="ij")
    grid = torch.stack([2 * (gx + flow[0]) / (w - 1) - 1, 2 * (gy + flow[1]) / (h - 1) - 1], -1)
    return F.grid_sample(ones, grid[None], align_corners=True)[0, 0]


def conv_case(gen, tensors, cases, name, cin, cout, h, w, k, stride, pad, dil, act):
    """One conv golden: random input, fan-in-scaled weights, bias; output after activation."""
    x = randn(gen, cin, h, w)
    wt = randn(gen, cout, cin, k, k, scale=1 / math.sqrt(cin * k * k))
    b = randn(gen, cout, scale=0.1)
    y = ACTIVATIONS[act](F.conv2d(x[None], wt, b, stride, pad, dil)[0])
    tensors.update({f"{name}.input": x, f"{name}.weight": wt, f"{name}.bias": b,
                    f"{name}.output": y})
    cases.append(dict(name=name, op="conv", in_c=cin, out_c=cout, h=h, w=w, k=k,
                      stride=stride, pad=pad, dil=dil, act=act))


def undistort_case(gen, tensors, cases, name, h, w, target, k, model, dist, fov):
    """One undistortion golden: random image, OpenCV's maps of its crop, the sampled crop."""
    img = torch.randint(0, 256, (h, w, 3), generator=gen, dtype=torch.uint8).numpy()
    # The documented --undistort-fov camera: fx' = w / (2 tan(fov / 2)), fy' = fx' fy / fx.
    focal = None if fov is None else w / (2 * math.tan(math.radians(fov) / 2))
    pinhole = k if fov is None else (focal, focal * k[1] / k[0], k[2], k[3])
    cv_model = "equidistant" if model == "equidistant" else "rational"
    out, (s, x1, y1), (mx, my) = ref.undistort_preprocess(img, k, cv_model, dist, pinhole, target)
    tensors.update({f"{name}.image": torch.from_numpy(img.astype(np.float64)),
                    f"{name}.output": out, f"{name}.map_x": torch.from_numpy(mx.astype(np.float64)),
                    f"{name}.map_y": torch.from_numpy(my.astype(np.float64))})
    case = dict(name=name, op="preprocess", h=h, w=w, th=target[0], tw=target[1], s=s, x1=x1,
                y1=y1, k=list(k), model=model, dist=list(dist), pinhole=list(pinhole))
    if fov is not None:
        case["fov"] = fov
    cases.append(case)


def kernel_goldens():
    """Small per-kernel cases: {tensor name: array} and the json case list."""
    tensors, cases = {}, []
    gen = torch.Generator().manual_seed(SEED)
    for name, cin, cout, h, w, k, stride, pad, dil, act in CONV_CASES:
        conv_case(gen, tensors, cases, name, cin, cout, h, w, k, stride, pad, dil, act)
    for name, cin, cout, h, w in DECONV_CASES:
        x = randn(gen, cin, h, w)
        wt = randn(gen, cin, cout, 4, 4, scale=1 / math.sqrt(cin * 4))
        b = randn(gen, cout, scale=0.1)
        y = F.conv_transpose2d(x[None], wt, b, stride=2, padding=1)[0]
        assert (y - naive_deconv(x, wt, b)).abs().max() < 1e-12
        tensors.update({f"{name}.input": x, f"{name}.weight": wt, f"{name}.bias": b,
                        f"{name}.output": y})
        cases.append(dict(name=name, op="deconv", in_c=cin, out_c=cout, h=h, w=w, k=4,
                          stride=2, pad=1))
    for name, c, h, w in CORR_CASES:
        a, b = randn(gen, c, h, w), randn(gen, c, h, w)
        corr = ref.correlation(a[None], b[None])[0]
        assert (corr - naive_corr(a, b)).abs().max() < 1e-12
        tensors.update({f"{name}.a": a, f"{name}.b": b, f"{name}.output": F.leaky_relu(corr, 0.1)})
        cases.append(dict(name=name, op="corr", c=c, h=h, w=w, max_disp=ref.MAX_DISP))
    for name, c, h, w in (("warp_a", 3, 8, 11), ("warp_b", 5, 13, 7)):
        x = randn(gen, c, h, w)
        flow = uniform(gen, -6, 6, 2, h, w) if name == "warp_a" else warp_b_flow(gen, h, w)
        flow = flow.to(torch.float32).to(F64)
        mask = raw_mask(flow)
        assert ((mask >= 0.99999) | (mask <= 0.9998)).all(), f"{name}: mask too close to 0.9999"
        y = ref.warp(x[None], flow[None])[0]
        assert (y - ref.warp_grid_sample(x[None], flow[None])[0]).abs().max() < 1e-12
        tensors.update({f"{name}.input": x, f"{name}.flow": flow, f"{name}.output": y})
        cases.append(dict(name=name, op="warp", c=c, h=h, w=w))
    th, tw = PRE_TARGET
    for name, h, w in PRE_CASES:
        img = torch.randint(0, 256, (h, w, 3), generator=gen, dtype=torch.uint8).numpy()
        out, (s, x1, y1) = ref.preprocess(img, PRE_TARGET)
        tensors.update({f"{name}.image": torch.from_numpy(img.astype(np.float64)),
                        f"{name}.output": out})
        cases.append(dict(name=name, op="preprocess", h=h, w=w, th=th, tw=tw, s=s, x1=x1, y1=y1))
    for case in UNDISTORT_CASES[:2]:
        undistort_case(gen, tensors, cases, *case)
    for case in CONV_VEC4_CASES:
        conv_case(gen, tensors, cases, *case)
    for case in UNDISTORT_CASES[2:]:
        undistort_case(gen, tensors, cases, *case)
    return {k: f32(v) for k, v in tensors.items()}, cases


# --------------------------------------------------------------------------- test images

def texture(x, y, rng_seed=2024):
    """Smooth colour texture (H, W, 3) in [0, 255] at continuous pixel coordinates x, y."""
    rng = np.random.default_rng(rng_seed)
    img = np.full(x.shape + (3,), 128.0)
    for _ in range(24):
        wavelength = rng.uniform(12.0, 160.0)
        angle = rng.uniform(0, np.pi)
        kx, ky = np.cos(angle) * 2 * np.pi / wavelength, np.sin(angle) * 2 * np.pi / wavelength
        phase = np.sin(kx * x + ky * y + rng.uniform(0, 2 * np.pi))
        img += phase[..., None] * rng.uniform(-14, 14, 3)
    for _ in range(40):
        cx, cy = rng.uniform(-20, 660), rng.uniform(-20, 500)
        radius = rng.uniform(6, 40)
        blob = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * radius ** 2))
        img += blob[..., None] * rng.uniform(-70, 70, 3)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def write_images():
    """frame0: texture; frame1: the same scene zoomed by 1.03 about the centre and shifted."""
    DATA.mkdir(parents=True, exist_ok=True)
    y, x = np.mgrid[0:480, 0:640].astype(np.float64)
    zoom, shift = 1.03, (5.0, -3.0)
    frames = [texture(x, y), texture(320 + (x - 320) / zoom + shift[0], 240 + (y - 240) / zoom + shift[1])]
    for k, frame in enumerate(frames):
        Image.fromarray(frame, "RGB").save(DATA / f"frame{k}.png", optimize=True)


def load_frames():
    """The two test images as decoded from the PNGs (RGB uint8)."""
    return [np.asarray(Image.open(DATA / f"frame{k}.png").convert("RGB")) for k in range(2)]


# --------------------------------------------------------------------------- network goldens

def flow_golden():
    """Full PWC forward on the test images with synthetic posefm weights (seed 7)."""
    (im1, (s, x1, y1)), (im2, _) = [ref.preprocess(f) for f in load_frames()]
    assert (s, x1, y1) == (1.0, 0, 16)
    weights = synth_state_dict("posefm", SEED)
    out = {}
    for dtype in (torch.float64, torch.float32):
        model = ref.build("posefm", weights, dtype)
        with torch.no_grad():
            flow, preds = model.flowNet(im1[None].to(dtype), im2[None].to(dtype))
        out[dtype] = flow[0], {k: v[0] for k, v in preds.items()}
    flow, preds = out[torch.float64]
    err = (out[torch.float32][0].to(F64) - flow).abs().max().item()
    print(f"flow: range [{flow.min():.4g}, {flow.max():.4g}] (x20 px), "
          f"max |torch f32 - f64| = {err:.3g}")
    tensors = {"flow": f32(flow), **{k: f32(v) for k, v in preds.items()}}
    meta = {"weights": f"synthetic posefm seed {SEED}", "images": "tests/data/frame0.png, frame1.png",
            "crop": "s=1 x1=0 y1=16", "units": "pixels of the 448x640 crop / 20",
            "torch_f32_vs_f64_max_abs": f"{err:.6g}"}
    save_file(tensors, GOLDEN / "flow_448x640.safetensors", meta)


def fmnet_golden():
    """FMNet encoder, vector field, ODE sampling (posefm) and regression (tartanvo) on the golden flow."""
    flow = load_file(str(GOLDEN / "flow_448x640.safetensors"))["flow"].to(F64)
    intr = ref.intrinsics_layer(320.0, 320.0, 320.0, 240.0, 480, 640)
    inp = torch.cat([flow, intr])[None]
    gen = torch.Generator().manual_seed(SEED)
    x = randn(gen, 5, 6)
    tau = uniform(gen, 0, 1, 5)
    x0 = ref.draw_x0(10, gen).to(torch.float32).to(F64)

    posefm = ref.build("posefm", synth_state_dict("posefm", SEED)).poseNet
    with torch.no_grad():
        features = posefm.encode(inp)[0]
        u = posefm.vector_field(features, x, tau)
    samples = ref.sample_batched(posefm, inp, x0)
    samples_loop = ref.sample_loop(posefm, inp, x0)
    diff = (samples - samples_loop).abs().max().item()
    print(f"fmnet: |u| max {u.abs().max():.4g}, samples range [{samples.min():.4g}, "
          f"{samples.max():.4g}], max |batched - loop| = {diff:.3g}")
    assert diff < 1e-9
    posefm.to(torch.float32)  # PyTorch's own float32 round-off, for the Rust tolerances
    with torch.no_grad():
        f_err = (posefm.encode(inp.float())[0].to(F64) - features).abs().max().item()
    s_err = (ref.sample_batched(posefm, inp.float(), x0.float()).to(F64) - samples).abs().max().item()
    print(f"fmnet: max |torch f32 - f64| features {f_err:.3g}, samples {s_err:.3g}")

    tartanvo = ref.build("tartanvo", synth_state_dict("tartanvo", SEED))
    with torch.no_grad():
        t_features = tartanvo.flowPoseNet.encode(inp)[0]
        motion = tartanvo.regress(inp)[0]
    print(f"tartanvo motion (before pose_std): {[round(v, 6) for v in motion.tolist()]}")

    tensors = {"flow": flow, "intrinsics": intr, "features": features, "x": x, "tau": tau, "u": u,
               "x0": x0, "samples": samples, "samples_loop": samples_loop,
               "tartanvo_motion": motion, "tartanvo_features": t_features}
    meta = {"weights": f"synthetic posefm / tartanvo seed {SEED}",
            "intrinsics": "fx=fy=320 cx=320 cy=240 of a 640x480 image, as the published loader builds it",
            "num_t": "5",
            "samples": "batched midpoint ODE, before pose_std",
            "batched_vs_loop_max_abs": f"{diff:.6g}",
            "torch_f32_vs_f64_max_abs_features": f"{f_err:.6g}",
            "torch_f32_vs_f64_max_abs_samples": f"{s_err:.6g}"}
    save_file({k: f32(v) for k, v in tensors.items()}, GOLDEN / "fmnet.safetensors", meta)


# --------------------------------------------------------------------------- KITTI-size goldens

def procedural_image(w, h, seed):
    """(h, w, 3) uint8 noise from an integer hash of the pixel index (the Rust tests build the same
    image): v = hash(((y * w + x) * 3 + c) + seed * 2^24) >> 24."""
    idx = (np.arange(h * w * 3, dtype=np.uint64) + np.uint64(seed) * np.uint64(1 << 24)) % (1 << 32)
    v = idx.astype(np.uint32)
    v = v * np.uint32(0x9E3779B1)
    v ^= v >> np.uint32(15)
    v = v * np.uint32(0x85EBCA77)
    v ^= v >> np.uint32(13)
    return (v >> np.uint32(24)).astype(np.uint8).reshape(h, w, 3)


def fnv1a64(data):
    h = 0xCBF29CE484222325
    for byte in data:
        h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def kitti_frame(frame):
    """A 1241x376 frame from a 640x480 test image: rows 52..428, columns mirrored about 639."""
    x = np.arange(1241)
    return np.ascontiguousarray(frame[52:428][:, np.where(x < 640, x, 1278 - x)])


def enlarge_goldens():
    """cv2's 8-bit enlargement + crop of procedural images (per-row digests of the network input
    bytes, BGR planes), the intrinsics layers of KITTI cameras, and the flow of two 1241x376
    frames, all through the published loader (reference.preprocess, reference.intrinsics_layer)."""
    cases = []
    for w, h, seed in ENLARGE_CASES:
        img = procedural_image(w, h, seed)
        s, nh, nw, x1, y1 = ref.crop_geometry(h, w)
        crop = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)[y1:y1 + 448, x1:x1 + 640]
        planes = np.ascontiguousarray(crop[..., ::-1].transpose(2, 0, 1))  # BGR, (3, 448, 640)
        net, _ = ref.preprocess(img)
        assert (np.rint(net.numpy() * 255) == planes).all()
        digests = [f"{fnv1a64(planes[:, y].tobytes()):016x}" for y in range(448)]
        cases.append(dict(w=w, h=h, seed=seed, enlarged_w=nw, enlarged_h=nh, x1=x1, y1=y1,
                          row_fnv1a64=digests))
    (GOLDEN / "enlarge.json").write_text(json.dumps(cases, indent=1) + "\n")

    tensors = {}
    for name, w, h, k in KITTI_LAYERS:
        tensors[f"intrinsics_{name}"] = f32(ref.intrinsics_layer(*k, h, w).to(F64))
    frames = [kitti_frame(f) for f in load_frames()]
    (im1, (s, x1, y1)), (im2, _) = [ref.preprocess(f) for f in frames]
    weights = synth_state_dict("posefm", SEED)
    model = ref.build("posefm", weights, torch.float64)
    with torch.no_grad():
        flow, _ = model.flowNet(im1[None], im2[None])
    tensors["flow"] = f32(flow[0])
    print(f"kitti-size flow: range [{flow.min():.4g}, {flow.max():.4g}] (x20 px), s={s:.6g} x1={x1} y1={y1}")
    meta = {"weights": f"synthetic posefm seed {SEED}",
            "images": "tests/data/frame{0,1}.png rows 52..428, columns x < 640 ? x : 1278 - x",
            "crop": f"s={s} x1={x1} y1={y1}", "units": "flow: pixels of the 448x640 crop / 20",
            "intrinsics": "; ".join(f"{n}: fx fy cx cy = {k}" for n, _, _, k in KITTI_LAYERS)}
    save_file(tensors, GOLDEN / "kitti_size.safetensors", meta)


# --------------------------------------------------------------------------- matrix goldens

def f16(t):
    """Rounded to f16 (nearest even), as the cooperative-matrix kernels stage their operands."""
    return t.to(torch.float16).to(F64)


def tf32(t):
    """Rounded to TF32 (f32 with a 10-bit mantissa, nearest even), PyTorch CUDA's default for
    convolution operands on tensor cores."""
    bits = t.to(torch.float32).view(torch.int32).to(torch.int64)
    keep = bits >> 13
    rest = bits & 0x1FFF
    up = (rest > 0x1000) | ((rest == 0x1000) & (keep & 1 == 1))
    rounded = ((keep + up.to(torch.int64)) << 13).to(torch.int32)
    return rounded.view(torch.float32).to(F64)


def matrix_goldens():
    """The conv kernel goldens with operands rounded to f16 (input and weights; bias and sums
    in f64), and the whole flow with every Conv2d's operands rounded to f16 and to TF32 (the
    deconvolutions and the cost volume stay exact, as in the engine)."""
    cases = json.loads((GOLDEN / "kernels.json").read_text())
    inputs = load_file(str(GOLDEN / "kernels.safetensors"))
    tensors = {}
    for c in (c for c in cases if c["op"] == "conv"):
        n = c["name"]
        x, wt, b = (inputs[f"{n}.{r}"].to(F64) for r in ("input", "weight", "bias"))
        y = F.conv2d(f16(x)[None], f16(wt), b, c["stride"], c["pad"], c["dil"])[0]
        tensors[f"{n}.output"] = f32(ACTIVATIONS[c["act"]](y))
    (im1, _), (im2, _) = [ref.preprocess(f) for f in load_frames()]
    weights = synth_state_dict("posefm", SEED)
    model = ref.build("posefm", weights, F64)
    exact = torch.nn.functional.conv2d
    meta = {"format": "posefm-matrix-goldens", "weights": f"synthetic posefm seed {SEED}",
            "units": "flow in pixels of the 448x640 crop / 20"}
    # The sampled pair of fmnet_golden (its x0, drawn after x and tau), from each flow.
    gen = torch.Generator().manual_seed(SEED)
    randn(gen, 5, 6), uniform(gen, 0, 1, 5)
    x0 = ref.draw_x0(10, gen).to(torch.float32).to(F64)
    intr = ref.intrinsics_layer(320.0, 320.0, 320.0, 240.0, 480, 640)
    flows, samples = {}, {}
    for name, rnd in (("exact", None), ("f16_operands", f16), ("tf32_operands", tf32)):
        if rnd is not None:
            torch.nn.functional.conv2d = lambda x, w, *a, r=rnd: exact(r(x), r(w), *a)
        try:
            with torch.no_grad():
                flows[name] = model.flowNet(im1[None].to(F64), im2[None].to(F64))[0][0]
                inp = torch.cat([flows[name], intr])[None]
                samples[name] = ref.sample_batched(model.poseNet, inp, x0)
        finally:
            torch.nn.functional.conv2d = exact
    for name in ("f16_operands", "tf32_operands"):
        tensors[f"flow_{name}"] = f32(flows[name])
        tensors[f"samples_{name}"] = f32(samples[name])
        err = (flows[name] - flows["exact"]).abs() * 20
        s_err = (samples[name] - samples["exact"]).abs().max()
        meta[f"flow_{name}_px"] = f"max {err.max():.4g} mean {err.mean():.4g}"
        meta[f"samples_{name}_pose_std"] = f"max {s_err:.4g}"
        print(f"{name}: flow max {err.max():.4g} px, mean {err.mean():.4g} px; "
              f"samples max {s_err:.4g} pose_std from f64")
    save_file(tensors, GOLDEN / "matrix.safetensors", meta)


PARTS = ("kernels", "images", "flow", "fmnet", "enlarge", "matrix")


def main(parts):
    GOLDEN.mkdir(parents=True, exist_ok=True)
    unknown = set(parts) - set(PARTS)
    if unknown:
        sys.exit(f"unknown parts {sorted(unknown)}; choose from {PARTS}")
    if "kernels" in parts:
        tensors, cases = kernel_goldens()
        save_file(tensors, GOLDEN / "kernels.safetensors", {"format": "posefm-kernel-goldens"})
        (GOLDEN / "kernels.json").write_text(json.dumps(cases, indent=1) + "\n")
        print(f"kernels: {len(cases)} cases, {len(tensors)} tensors")
    if "images" in parts:
        write_images()
    if "flow" in parts:
        flow_golden()
    if "fmnet" in parts:
        fmnet_golden()
    if "enlarge" in parts:
        enlarge_goldens()
    if "matrix" in parts:
        matrix_goldens()
    for path in sorted(list(GOLDEN.iterdir()) + list(DATA.iterdir())):
        print(f"{path.relative_to(ROOT)}\t{path.stat().st_size} bytes")


if __name__ == "__main__":
    main(sys.argv[1:] or PARTS)
