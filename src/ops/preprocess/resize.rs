//! The intrinsics layer of the pose input (spec 2.3), built on the CPU once per camera as the
//! published loader builds it: a per-pixel plane of the original image, enlarged with the image
//! by OpenCV's float `INTER_LINEAR` resize at the crop's taps, cropped, then shrunk by
//! torchvision's antialiased bilinear `Resize`.

use super::{Crop, LinearTap};
use crate::geometry::Intrinsics;

/// The intrinsics layer (spec 2.3) at network resolution `h x w`, built as PoseFM's loader
/// builds it: L(u, v) = ((u - cx + 0.5) / fx, (v - cy + 0.5) / fy) in f32 at every pixel of the
/// original image, enlarged with the image (OpenCV's float `INTER_LINEAR`, f32 arithmetic),
/// cropped, then shrunk by torchvision's antialiased bilinear `Resize`.
pub fn intrinsics_layer(crop: &Crop, k: &Intrinsics, h: u32, w: u32) -> Vec<f32> {
    let along = |n: u32, f: f64, c: f64| -> Vec<f32> {
        (0..n)
            .map(|u| (u as f32 - c as f32 + 0.5) / f as f32)
            .collect()
    };
    let (lu, lv) = (along(crop.src_w, k.fx, k.cx), along(crop.src_h, k.fy, k.cy));
    let (cols, rows) = (crop.column_taps(), crop.row_taps());
    let mut out = Vec::with_capacity(2 * (h * w) as usize);
    let channels: [&dyn Fn(u32, u32) -> f32; 2] = [&|u, _| lu[u as usize], &|_, v| lv[v as usize]];
    for channel in channels {
        let resized = float_resize(&cols, &rows, channel);
        out.extend(antialiased_shrink(&resized, crop.out_h, crop.out_w, h, w));
    }
    out
}

/// OpenCV's float `INTER_LINEAR` resize of `value(u, v)` at the crop's taps: each row's
/// horizontal sum, then the vertical pass, in f32. Row-major, rows x columns.
fn float_resize(
    cols: &[LinearTap],
    rows: &[LinearTap],
    value: &dyn Fn(u32, u32) -> f32,
) -> Vec<f32> {
    let horizontal =
        |v: u32, c: &LinearTap| value(c.i0, v) * (1.0 - c.frac) + value(c.i1, v) * c.frac;
    rows.iter()
        .flat_map(|r| {
            cols.iter()
                .map(move |c| horizontal(r.i0, c) * (1.0 - r.frac) + horizontal(r.i1, c) * r.frac)
        })
        .collect()
}

/// PyTorch's antialiased bilinear resize (`interpolate(..., antialias=True)`, what torchvision's
/// `Resize` does to a tensor) of an `in_h x in_w` plane to `out_h x out_w`, separable, in f64.
fn antialiased_shrink(plane: &[f32], in_h: u32, in_w: u32, out_h: u32, out_w: u32) -> Vec<f32> {
    let (tx, ty) = (antialiased_taps(in_w, out_w), antialiased_taps(in_h, out_h));
    let apply = |(first, weights): &(usize, Vec<f64>), at: &dyn Fn(usize) -> f64| -> f64 {
        weights
            .iter()
            .enumerate()
            .map(|(j, wt)| wt * at(first + j))
            .sum()
    };
    let horizontal: Vec<f64> = (0..in_h as usize)
        .flat_map(|y| {
            let row = &plane[y * in_w as usize..(y + 1) * in_w as usize];
            tx.iter().map(move |t| apply(t, &|x| row[x] as f64))
        })
        .collect();
    let ow = out_w as usize;
    ty.iter()
        .flat_map(|t| {
            (0..ow)
                .map(|x| apply(t, &|y| horizontal[y * ow + x]) as f32)
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The taps of PyTorch's antialiased bilinear filter from `n_in` to `n_out` samples: for each
/// output, its first input and normalised triangle weights (support scale, at least 1).
fn antialiased_taps(n_in: u32, n_out: u32) -> Vec<(usize, Vec<f64>)> {
    let scale = n_in as f64 / n_out as f64;
    let (support, inv_scale) = if scale >= 1.0 {
        (scale, 1.0 / scale)
    } else {
        (1.0, 1.0)
    };
    (0..n_out)
        .map(|i| {
            let center = scale * (i as f64 + 0.5);
            // C++'s truncating casts, as in ATen's _compute_indices_min_size_weights_aa.
            let first = ((center - support + 0.5) as i64).max(0) as usize;
            let end = ((center + support + 0.5) as i64).min(n_in as i64) as usize;
            let weights: Vec<f64> = (first..end)
                .map(|j| (1.0 - ((j as f64 - center + 0.5) * inv_scale).abs()).max(0.0))
                .collect();
            let total: f64 = weights.iter().sum();
            (first, weights.into_iter().map(|v| v / total).collect())
        })
        .collect()
}
