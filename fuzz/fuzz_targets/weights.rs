//! `Weights::parse`: the safetensors header checks, deserialisation, variant detection and the
//! per-tensor name, shape, dtype and finiteness validation. Any input must give Ok or Err.
#![no_main]
use std::path::Path;

use libfuzzer_sys::fuzz_target;
use posefm::Weights;

fuzz_target!(|data: &[u8]| {
    match Weights::parse(data, Path::new("fuzz.safetensors")) {
        Ok(w) => {
            // What validates holds every tensor of its variant, with its shape, all finite.
            for (name, shape) in w.list() {
                let t = w.get(&name).expect("validated weights hold every listed tensor");
                assert_eq!(t.shape, shape, "{name}");
                assert!(t.data.iter().all(|v| v.is_finite()), "{name}");
            }
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.safetensors: "), "errors name the file: {e}"),
    }
});
