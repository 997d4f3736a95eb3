//! Middlebury .flo reader: what reads writes back to the same bytes; small fields render.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use posefm::io::flo::FlowField;

fuzz_target!(|data: &[u8]| {
    if let Ok(f) = FlowField::from_flo(data, Path::new("fuzz.flo")) {
        assert_eq!(f.data.len(), 2 * f.width as usize * f.height as usize);
        assert_eq!(f.to_flo(), data, "round trip");
        if f.data.len() <= 2 * 4096 {
            let png = f.to_color();
            assert_eq!((png.width(), png.height()), (f.width, f.height));
        }
    }
});
