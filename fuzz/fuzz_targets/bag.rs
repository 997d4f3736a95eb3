//! ROS 2 bags (MCAP) as `posefm run --bag` and `posefm bag-info` read them: the MCAP reader,
//! the CDR decoding of sensor_msgs/Image, CompressedImage and CameraInfo, and the pixel
//! conversions. The input is written to a temporary file (the reader takes a path). Checked:
//! no panic; every message whose header reads decodes to that size or gives an error.
#![no_main]
use libfuzzer_sys::fuzz_target;
use posefm::io::bag::{self, BagImages};
use posefm::Intrinsics;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("posefm-fuzz-bag-{}.mcap", std::process::id()));
    std::fs::write(&path, data).unwrap();
    let _ = bag::info_text(&path);
    // Without a camera (CameraInfo decoded), and with one (every topic listed).
    let _ = bag::sequence(&path, None, None, None);
    let k = Intrinsics::new(100.0, 100.0, 16.0, 12.0).unwrap();
    let Ok(seq) = bag::sequence(&path, None, Some(k), None) else { return };
    let first = seq.frames[0].message.as_ref().unwrap();
    let Ok(mut images) = BagImages::open(&path, first) else { return };
    for f in &seq.frames {
        let m = f.message.as_ref().unwrap();
        let Ok((w, h)) = m.header else { continue };
        // Sizes beyond what the fuzzer should spend its time on are left out.
        if w as u64 * h as u64 > 2048 * 2048 {
            continue;
        }
        if let Ok(img) = images.load(m.index) {
            assert_eq!((img.width, img.height), (w, h), "header and decoder disagree");
            assert_eq!(img.rgba.len() as u64, 4 * w as u64 * h as u64);
        }
    }
});
