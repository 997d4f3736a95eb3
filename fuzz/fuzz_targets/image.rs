//! Image bytes into the CPU part of preprocessing: `posefm run`'s header check, the frame
//! decoder (`io::image::decode_frame`: `Image::decode` plus the truncated-JPEG check), the crop and
//! enlargement rule (`ops::Crop`) and the intrinsics layer. No GPU.
//!
//! Inputs whose header declares more than 2048 x 2048 pixels are not decoded (the decoder's own
//! allocation limit handles those; the bad-input tests cover it): decoding them would spend the
//! fuzzer's time zeroing buffers. The intrinsics layer depends on the frame's size alone (the
//! camera is made from it), so it is built once per size: at a few milliseconds per layer it
//! would otherwise cap the target at a few hundred executions a second.
#![no_main]
use std::cell::RefCell;
use std::collections::HashSet;
use std::io::Cursor;

use libfuzzer_sys::fuzz_target;
use posefm::engine::{NET_H, NET_W};
use posefm::ops::preprocess::intrinsics_layer;
use posefm::ops::Crop;
use posefm::Intrinsics;

fuzz_target!(|data: &[u8]| {
    // The rule on any size (the first 8 bytes as width and height).
    if data.len() >= 8 {
        let w = u32::from_le_bytes(data[0..4].try_into().unwrap());
        let h = u32::from_le_bytes(data[4..8].try_into().unwrap());
        check_crop(w, h);
    }
    let header = image::ImageReader::new(Cursor::new(data)).with_guessed_format().ok().and_then(|r| r.into_dimensions().ok());
    if header.is_some_and(|(w, h)| w as u64 * h as u64 > 2048 * 2048) {
        return;
    }
    if let Ok(img) = posefm::io::image::decode_frame(data) {
        assert_eq!(img.rgba.len() as u64, 4 * img.width as u64 * img.height as u64);
        // `posefm run` checks every frame's size from its header before the GPU starts.
        assert_eq!(header, Some((img.width, img.height)), "header and decoder disagree");
        let crop = check_crop(img.width, img.height).expect("a decoded image has pixels");
        if LAYER_SIZES.with(|sizes| sizes.borrow_mut().insert((img.width, img.height))) {
            let k = Intrinsics::new(0.9 * img.width as f64, 0.9 * img.width as f64, img.width as f64 / 2.0, img.height as f64 / 2.0).unwrap();
            let layer = intrinsics_layer(&crop, &k, NET_H / 4, NET_W / 4);
            assert!(layer.iter().all(|v| v.is_finite()));
        }
    }
});

thread_local! {
    /// The frame sizes whose intrinsics layer was checked.
    static LAYER_SIZES: RefCell<HashSet<(u32, u32)>> = RefCell::new(HashSet::new());
}

/// Crop::new is Ok for every non-empty size, and its window lies inside the enlarged image.
fn check_crop(w: u32, h: u32) -> Option<Crop> {
    match Crop::new(w, h, NET_W, NET_H) {
        Ok(c) => {
            assert!(w > 0 && h > 0);
            assert!(c.scale >= 1.0 && c.scale.is_finite());
            let ew = (w as f64 * c.scale + 0.5).floor().min(u32::MAX as f64) as u64;
            let eh = (h as f64 * c.scale + 0.5).floor().min(u32::MAX as f64) as u64;
            assert!(c.x1 as u64 + NET_W as u64 <= ew && c.y1 as u64 + NET_H as u64 <= eh, "{c:?}");
            if w >= NET_W && h >= NET_H {
                assert_eq!(c.scale, 1.0, "larger images are only cropped");
            }
            Some(c)
        }
        Err(e) => {
            assert!(w == 0 || h == 0, "{w}x{h}: {e}");
            None
        }
    }
}
