"""Independent PyTorch reference of PoseFM+PWC (see docs/spec.md).

Module names reproduce the published checkpoint keys (state_dict.tsv beside this file):
`flowNet.*` is PWC-DC (spec section 3), `poseNet.*` the FMNet vector field (section 4) and, in the
TartanVO regression variant, `flowPoseNet.*` the same encoder and heads without the embedding.

Run `python3 weights-format/reference.py --check` to verify names, shapes and the warp.
"""

import argparse
import math
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torchvision.transforms import v2

TSV_PATH = Path(__file__).with_name("state_dict.tsv")
VARIANTS = ("posefm", "tartanvo")
TARGET = (448, 640)
POSE_STD = (0.13, 0.13, 0.13, 0.013, 0.013, 0.013)
MAX_DISP = 4
EMBEDDING_PREFIXES = ("poseNet.noise_emb.", "poseNet.time_emb.", "poseNet.emb_map.")


# --------------------------------------------------------------------------- tensor names

def read_tsv(path=TSV_PATH):
    """Ordered {name: shape} of a PoseFM checkpoint, read from the TSV."""
    names = {}
    for line in Path(path).read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, shape = line.split("\t")
        names[name] = tuple(int(d) for d in shape.strip("()").split(",") if d.strip())
    return names


def variant_names(variant):
    """Ordered {name: shape} of one variant: `posefm` as in the TSV, `tartanvo` with flowPoseNet.*."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}, expected one of {VARIANTS}")
    names = read_tsv()
    if variant == "posefm":
        return names
    out = {}
    for name, shape in names.items():
        if name.startswith(EMBEDDING_PREFIXES):
            continue
        if name.startswith("poseNet."):
            name = "flowPoseNet." + name[len("poseNet."):]
        out[name] = shape
    return out


# --------------------------------------------------------------------------- preprocessing

def crop_geometry(h, w, target=TARGET):
    """(s, enlarged height, enlarged width, x1, y1) of the spec's enlarge-then-centre-crop rule."""
    th, tw = target
    s = max(th / h, tw / w)
    if s > 1:
        nh, nw = math.floor(h * s + 0.5), math.floor(w * s + 0.5)
    else:
        s, nh, nw = 1.0, h, w
    return s, nh, nw, (nw - tw) // 2, (nh - th) // 2


def preprocess(img_rgb_u8, target=TARGET):
    """RGB uint8 (H, W, 3) -> float64 tensor (3, th, tw) in BGR order / 255, and (s, x1, y1).

    The published loader (voloader's CropCenter): when s = max(th/H, tw/W) > 1 the 8-bit image
    is enlarged by OpenCV's cv2.resize(INTER_LINEAR) and only then divided by 255; then the
    centre crop.
    """
    img = np.asarray(img_rgb_u8, dtype=np.uint8)
    h, w = img.shape[:2]
    th, tw = target
    s, nh, nw, cx1, cy1 = crop_geometry(h, w, target)
    if s > 1:
        img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)
    crop = img[cy1:cy1 + th, cx1:cx1 + tw, ::-1].astype(np.float64) / 255.0
    return torch.from_numpy(np.ascontiguousarray(crop.transpose(2, 0, 1))), (s, cx1, cy1)


def undistortion_maps(h, w, k, model, dist, pinhole=None, target=TARGET):
    """OpenCV's float maps (CV_32FC1) of the crop of the enlarged undistorted image: for each network
    pixel, its position in the distorted source image, and (s, x1, y1).

    The undistorted image is the pinhole camera `pinhole` = (fx, fy, cx, cy) (default: k) at the
    source's size; the crop's pixels sit in it where the enlargement puts them (cv2.resize's
    positions, (d + 0.5) W / W' - 0.5, affine in d), so the maps are those of
    cv2.initUndistortRectifyMap (model "rational": k1 k2 p1 p2 k3 [k4 k5 k6]) or
    cv2.fisheye.initUndistortRectifyMap ("equidistant": k1..k4) for the pinhole camera with that
    affine map folded into its matrix, at the crop's size."""
    th, tw = target
    s, nh, nw, x1, y1 = crop_geometry(h, w, target)
    fx, fy, cx, cy = pinhole or k
    ax, ay = 1.0 / (nw / w), 1.0 / (nh / h)       # cv2.resize's scale_x, scale_y
    bx, by = 0.5 * ax - 0.5 + ax * x1, 0.5 * ay - 0.5 + ay * y1
    new_k = np.array([[fx / ax, 0, (cx - bx) / ax], [0, fy / ay, (cy - by) / ay], [0, 0, 1]])
    cam = np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])
    d = np.array(dist, dtype=np.float64)
    if model == "equidistant":
        mx, my = cv2.fisheye.initUndistortRectifyMap(cam, d, np.eye(3), new_k, (tw, th), cv2.CV_32FC1)
    else:
        mx, my = cv2.initUndistortRectifyMap(cam, d, None, new_k, (tw, th), cv2.CV_32FC1)
    return mx, my, (s, x1, y1)


def bilinear_zero(img_rgb_u8, mx, my):
    """float64 bilinear sampling of an RGB uint8 image at positions (mx, my), zero outside (the
    constant border of cv2.remap), -> (3, h, w) in BGR order / 255."""
    img = np.asarray(img_rgb_u8, dtype=np.float64)
    h, w = img.shape[:2]
    ud, vd = mx.astype(np.float64), my.astype(np.float64)
    x0, y0 = np.floor(ud), np.floor(vd)
    out = np.zeros(mx.shape + (3,))
    for dy in (0, 1):
        for dx in (0, 1):
            xi, yi = x0 + dx, y0 + dy
            wgt = (1 - np.abs(ud - xi)) * (1 - np.abs(vd - yi))
            inside = (xi >= 0) & (xi <= w - 1) & (yi >= 0) & (yi <= h - 1)
            xi = np.clip(xi, 0, w - 1).astype(np.int64)
            yi = np.clip(yi, 0, h - 1).astype(np.int64)
            out += (wgt * inside)[..., None] * img[yi, xi]
    crop = out[..., ::-1] / 255.0
    return torch.from_numpy(np.ascontiguousarray(crop.transpose(2, 0, 1)))


def undistort_preprocess(img_rgb_u8, k, model, dist, pinhole=None, target=TARGET):
    """preprocess() of an image through a lens: the crop of the enlarged undistorted image in one
    float bilinear resampling of the source at OpenCV's map positions; also the maps."""
    h, w = img_rgb_u8.shape[:2]
    mx, my, geometry = undistortion_maps(h, w, k, model, dist, pinhole, target)
    return bilinear_zero(img_rgb_u8, mx, my), geometry, (mx, my)


def make_intrinsics_layer(w, h, fx, fy, ox, oy):
    """TartanVO's / PoseFM's intrinsics layer at full resolution, (h, w, 2) float32."""
    ww, hh = np.meshgrid(range(w), range(h))
    ww = (ww.astype(np.float32) - np.float32(ox) + np.float32(0.5)) / np.float32(fx)
    hh = (hh.astype(np.float32) - np.float32(oy) + np.float32(0.5)) / np.float32(fy)
    return np.stack((ww, hh)).transpose(1, 2, 0)


def intrinsics_layer(fx, fy, cx, cy, h, w, target=TARGET):
    """Intrinsics layer (2, th/4, tw/4) of an h x w image as the published loader builds it (spec
    2.3): at full resolution in float32, enlarged with the image by cv2's float INTER_LINEAR,
    cropped, then shrunk by torchvision's transforms.v2.Resize (bilinear, antialiased)."""
    th, tw = target
    s, nh, nw, x1, y1 = crop_geometry(h, w, target)
    layer = make_intrinsics_layer(w, h, fx, fy, cx, cy)
    if s > 1:
        layer = cv2.resize(layer, (nw, nh), interpolation=cv2.INTER_LINEAR)
    crop = torch.from_numpy(np.ascontiguousarray(layer[y1:y1 + th, x1:x1 + tw].transpose(2, 0, 1)))
    return v2.Resize((th // 4, tw // 4), antialias=True)(crop)


# --------------------------------------------------------------------------- PWC kernels

def correlation(a, b, md=MAX_DISP):
    """Cost volume (N, (2md+1)^2, H, W): channel (dy+md)*(2md+1) + (dx+md) = mean_c a * b(shifted)."""
    n, c, h, w = a.shape
    bp = F.pad(b, (md, md, md, md))
    d = 2 * md + 1
    out = [(a * bp[:, :, dy:dy + h, dx:dx + w]).sum(1) for dy in range(d) for dx in range(d)]
    return torch.stack(out, 1) / c


def warp(x, flow):
    """Bilinear sample of x (N,C,H,W) at pixel + flow (N,2,H,W), zero outside, masked at 0.9999."""
    n, c, h, w = x.shape
    gy, gx = torch.meshgrid(torch.arange(h, dtype=x.dtype), torch.arange(w, dtype=x.dtype),
                            indexing="ij")
    px, py = gx + flow[:, 0], gy + flow[:, 1]
    x0, y0 = torch.floor(px), torch.floor(py)
    wx, wy = px - x0, py - y0
    flat = x.reshape(n, c, h * w)
    out = torch.zeros_like(x)
    mask = torch.zeros(n, 1, h, w, dtype=x.dtype)
    for dy, dx, weight in ((0, 0, (1 - wy) * (1 - wx)), (0, 1, (1 - wy) * wx),
                           (1, 0, wy * (1 - wx)), (1, 1, wy * wx)):
        xi, yi = x0 + dx, y0 + dy
        valid = (xi >= 0) & (xi <= w - 1) & (yi >= 0) & (yi <= h - 1)
        weight = (weight * valid)[:, None]
        idx = (yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)).long().reshape(n, 1, h * w)
        out += torch.gather(flat, 2, idx.expand(n, c, h * w)).reshape(n, c, h, w) * weight
        mask += weight
    return out * (mask >= 0.9999).to(x.dtype)


def warp_grid_sample(x, flow):
    """The published warp (grid_sample, align_corners=True); used to cross-check `warp`."""
    n, c, h, w = x.shape
    gy, gx = torch.meshgrid(torch.arange(h, dtype=x.dtype), torch.arange(w, dtype=x.dtype),
                            indexing="ij")
    vx = 2.0 * (gx + flow[:, 0]) / max(w - 1, 1) - 1.0
    vy = 2.0 * (gy + flow[:, 1]) / max(h - 1, 1) - 1.0
    grid = torch.stack([vx, vy], -1)
    out = F.grid_sample(x, grid, align_corners=True)
    mask = F.grid_sample(torch.ones_like(x), grid, align_corners=True)
    return out * (mask >= 0.9999).to(x.dtype)


# --------------------------------------------------------------------------- PWC-DC

def conv_lrelu(cin, cout, stride=1, dilation=1):
    """3x3 conv (padding = dilation) + LeakyReLU(0.1): keys `<name>.0.weight`."""
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, dilation, dilation), nn.LeakyReLU(0.1))


def predict_flow(cin):
    """Linear 3x3 conv to 2 channels."""
    return nn.Conv2d(cin, 2, 3, 1, 1)


def deconv(cin, cout):
    """Linear ConvTranspose2d, kernel 4, stride 2, padding 1 (doubles the size)."""
    return nn.ConvTranspose2d(cin, cout, 4, 2, 1)


class PWCDCNet(nn.Module):
    """PWC-DC optical flow (TartanVO weights); output flow at 1/4 resolution in pixels / 20."""

    PYRAMID = (3, 16, 32, 64, 96, 128, 196)
    DENSE = (128, 128, 96, 64, 32)
    CONTEXT = ((128, 1), (128, 2), (128, 4), (96, 8), (64, 16), (32, 1))

    def __init__(self):
        super().__init__()
        for lvl in range(1, 7):
            cin, cout = self.PYRAMID[lvl - 1], self.PYRAMID[lvl]
            names = ("conv6aa", "conv6a", "conv6b") if lvl == 6 else \
                (f"conv{lvl}a", f"conv{lvl}aa", f"conv{lvl}b")
            for k, name in enumerate(names):
                setattr(self, name, conv_lrelu(cin if k == 0 else cout, cout, 2 if k == 0 else 1))
        nd = (2 * MAX_DISP + 1) ** 2
        dense_total = sum(self.DENSE)
        for lvl in range(6, 1, -1):
            od = nd if lvl == 6 else nd + self.PYRAMID[lvl] + 4
            width = od
            for j, out in enumerate(self.DENSE):
                setattr(self, f"conv{lvl}_{j}", conv_lrelu(width, out))
                width += out
            setattr(self, f"predict_flow{lvl}", predict_flow(od + dense_total))
            setattr(self, f"deconv{lvl}", deconv(2, 2))
            if lvl > 2:
                setattr(self, f"upfeat{lvl}", deconv(od + dense_total, 2))
        width = nd + self.PYRAMID[2] + 4 + dense_total
        for k, (out, dil) in enumerate(self.CONTEXT, start=1):
            setattr(self, f"dc_conv{k}", conv_lrelu(width, out, dilation=dil))
            width = out
        self.dc_conv7 = predict_flow(width)

    def pyramid(self, im):
        """Six feature levels [c1, ..., c6] of one image."""
        feats, x = [], im
        for lvl in range(1, 7):
            names = ("conv6aa", "conv6a", "conv6b") if lvl == 6 else \
                (f"conv{lvl}a", f"conv{lvl}aa", f"conv{lvl}b")
            for name in names:
                x = getattr(self, name)(x)
            feats.append(x)
        return feats

    def forward(self, im1, im2):
        """Final flow (N,2,H/4,W/4) and the pre-context predictions {'flow6': ..., 'flow2': ...}."""
        f1, f2 = self.pyramid(im1), self.pyramid(im2)
        preds = {}
        for lvl in range(6, 1, -1):
            c1, c2 = f1[lvl - 1], f2[lvl - 1]
            if lvl == 6:
                x = F.leaky_relu(correlation(c1, c2), 0.1)
            else:
                warped = warp(c2, up_flow * (20.0 / 2 ** lvl))
                x = torch.cat([F.leaky_relu(correlation(c1, warped), 0.1), c1, up_flow, up_feat], 1)
            for j in range(len(self.DENSE)):
                x = torch.cat([getattr(self, f"conv{lvl}_{j}")(x), x], 1)
            flow = getattr(self, f"predict_flow{lvl}")(x)
            preds[f"flow{lvl}"] = flow
            if lvl > 2:
                up_flow = getattr(self, f"deconv{lvl}")(flow)
                up_feat = getattr(self, f"upfeat{lvl}")(x)
        for k in range(1, 7):
            x = getattr(self, f"dc_conv{k}")(x)
        return flow + self.dc_conv7(x), preds


# --------------------------------------------------------------------------- FMNet

def conv_relu(cin, cout, kernel=3, stride=1, padding=1):
    """Conv + ReLU: keys `<name>.0.weight`."""
    return nn.Sequential(nn.Conv2d(cin, cout, kernel, stride, padding), nn.ReLU())


def linear_relu(cin, cout):
    """Linear + ReLU: keys `<name>.0.weight`."""
    return nn.Sequential(nn.Linear(cin, cout), nn.ReLU())


class BasicBlock(nn.Module):
    """y = relu(conv2(relu(conv1(x))) + shortcut(x)), no batch norm."""

    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = conv_relu(cin, cout, 3, stride, 1)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1)
        self.downsample = nn.Conv2d(cin, cout, 1, stride) if stride != 1 or cin != cout else None

    def forward(self, x):
        shortcut = x if self.downsample is None else self.downsample(x)
        return F.relu(self.conv2(self.conv1(x)) + shortcut)


def head():
    """Linear 1536->128 ReLU, 128->32 ReLU, 32->3."""
    return nn.Sequential(linear_relu(1536, 128), linear_relu(128, 32), nn.Linear(32, 3))


class FMNet(nn.Module):
    """Flow + intrinsics encoder and pose heads; with `flow_matching` the vector field u(f, x, tau)."""

    BLOCKS = (3, 4, 6, 7, 3)
    WIDTHS = (64, 128, 128, 256, 256)
    FEATURES = 1536

    def __init__(self, flow_matching=True):
        super().__init__()
        self.firstconv = nn.Sequential(conv_relu(4, 32, stride=2), conv_relu(32, 32),
                                       conv_relu(32, 32))
        cin = 32
        for k, (blocks, width) in enumerate(zip(self.BLOCKS, self.WIDTHS), start=1):
            layer = [BasicBlock(cin if b == 0 else width, width, 2 if b == 0 else 1)
                     for b in range(blocks)]
            setattr(self, f"layer{k}", nn.Sequential(*layer))
            cin = width
        self.flow_matching = flow_matching
        if flow_matching:
            self.noise_emb = nn.Linear(6, self.FEATURES)
            self.time_emb = nn.Linear(1, self.FEATURES)
            self.emb_map = nn.Sequential(*[linear_relu(3 * self.FEATURES if k == 0 else self.FEATURES,
                                                       self.FEATURES) for k in range(3)])
        self.voflow_trans = head()
        self.voflow_rot = head()

    def encode(self, inp):
        """Features f (N, 1536) of concat(flow, intrinsics) (N, 4, 112, 160)."""
        x = self.firstconv(inp)
        for k in range(1, 6):
            x = getattr(self, f"layer{k}")(x)
        return x.flatten(1)

    def heads(self, h):
        """concat(trans, rot) (N, 6)."""
        return torch.cat([self.voflow_trans(h), self.voflow_rot(h)], 1)

    def vector_field(self, f, x, tau):
        """u (M, 6) for features f (1536,) or (M, 1536), samples x (M, 6), times tau (M,)."""
        m = x.shape[0]
        f = f.reshape(-1, self.FEATURES).expand(m, -1)
        h = torch.cat([f, self.time_emb(tau.reshape(m, 1)), self.noise_emb(x)], 1)
        return self.heads(self.emb_map(h))

    def forward(self, inp, x, tau):
        """Published interface: encoder and vector field in one call."""
        return self.vector_field(self.encode(inp), x, tau)


class PoseFM(nn.Module):
    """flowNet (PWC-DC) + poseNet (FMNet vector field)."""

    def __init__(self):
        super().__init__()
        self.flowNet = PWCDCNet()
        self.poseNet = FMNet(flow_matching=True)


class TartanVO(nn.Module):
    """flowNet (PWC-DC) + flowPoseNet (regression: heads read the features directly)."""

    def __init__(self):
        super().__init__()
        self.flowNet = PWCDCNet()
        self.flowPoseNet = FMNet(flow_matching=False)

    def regress(self, inp):
        """Normalised motion (N, 6), before pose_std."""
        return self.flowPoseNet.heads(self.flowPoseNet.encode(inp))


def build(variant, state_dict=None, dtype=torch.float64):
    """Model of `variant` in eval mode, optionally loaded (strictly) from a state dict."""
    model = {"posefm": PoseFM, "tartanvo": TartanVO}[variant]()
    if state_dict is not None:
        model.load_state_dict({k: torch.as_tensor(v) for k, v in state_dict.items()}, strict=True)
    return model.to(dtype).eval()


# --------------------------------------------------------------------------- sampling

def draw_x0(m, generator, dtype=torch.float64):
    """m initial samples (m, 6): translation ~ N(0, I3), rotation vector of a uniform rotation."""
    t = torch.randn(m, 3, generator=generator, dtype=torch.float64)
    q = torch.randn(m, 4, generator=generator, dtype=torch.float64)
    q = q / q.norm(dim=1, keepdim=True)
    q = q * torch.where(q[:, :1] < 0, -1.0, 1.0)  # w >= 0: angle in [0, pi]
    v = q[:, 1:]
    sin_half = v.norm(dim=1, keepdim=True)
    angle = 2 * torch.atan2(sin_half, q[:, :1])
    r = torch.where(sin_half > 0, v / sin_half.clamp_min(1e-300) * angle, torch.zeros_like(v))
    return torch.cat([t, r], 1).to(dtype)


def midpoint(u, x0, num_t=5):
    """Integrate dx/dtau = u(x, tau) from 0 to 1 on linspace(0, 1, num_t) with the midpoint rule."""
    ts = torch.linspace(0, 1, num_t, dtype=torch.float64).tolist()
    x = x0
    for t0, t1 in zip(ts[:-1], ts[1:]):
        h = t1 - t0
        tau = torch.full((x.shape[0],), t0, dtype=x.dtype)
        x_mid = x + (h / 2) * u(x, tau)
        x = x + h * u(x_mid, tau + h / 2)
    return x


def sample_batched(posenet, inp, x0, num_t=5):
    """All samples at once: one encoder pass, batched vector-field evaluations. Before pose_std."""
    with torch.no_grad():
        f = posenet.encode(inp)
        return midpoint(lambda x, tau: posenet.vector_field(f, x, tau), x0, num_t)


def sample_loop(posenet, inp, x0, num_t=5):
    """Published loop: each sample integrated on its own, full network at every evaluation."""
    with torch.no_grad():
        return torch.cat([midpoint(lambda x, tau: posenet(inp, x, tau), x0[i:i + 1], num_t)
                          for i in range(x0.shape[0])])


def scale_pose(samples):
    """Multiply normalised motions (..., 6) by pose_std."""
    return samples * torch.tensor(POSE_STD, dtype=samples.dtype)


# --------------------------------------------------------------------------- self-check

def check():
    """Assert state_dict names/shapes (in order) equal the TSV, the warp matches grid_sample,
    and the forward passes produce the documented shapes."""
    for variant in VARIANTS:
        expected = variant_names(variant)
        model = build(variant, dtype=torch.float32)
        got = {k: tuple(v.shape) for k, v in model.state_dict().items()}
        assert list(got.items()) == list(expected.items()), f"{variant}: state_dict differs from TSV"
        print(f"{variant}: {len(got)} tensors, {sum(math.prod(s) for s in got.values())} parameters"
              " match state_dict.tsv")
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 5, 9, 13, generator=g, dtype=torch.float64)
    flow = torch.randn(2, 2, 9, 13, generator=g, dtype=torch.float64) * 4
    flow[0, :, ::3] = torch.round(flow[0, :, ::3])
    diff = (warp(x, flow) - warp_grid_sample(x, flow)).abs().max().item()
    assert diff < 1e-12, diff
    print(f"warp vs grid_sample: max |diff| = {diff:.3g}")
    model = build("posefm", dtype=torch.float32)
    with torch.no_grad():
        im = torch.rand(1, 3, 128, 192, generator=g)
        out, preds = model.flowNet(im, im)
        assert out.shape == (1, 2, 32, 48) and preds["flow6"].shape == (1, 2, 2, 3)
        inp = torch.randn(1, 4, 112, 160, generator=g)
        f = model.poseNet.encode(inp)
        u = model.poseNet.vector_field(f, torch.zeros(3, 6), torch.zeros(3))
        assert f.shape == (1, 1536) and u.shape == (3, 6)
    print("forward shapes ok")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="run the self-check")
    if parser.parse_args().check:
        check()
    else:
        parser.print_help()
