//! `--x0` files (initial samples): rows of 6 finite numbers or an error naming the line.
#![no_main]
use libfuzzer_sys::fuzz_target;
use posefm::model::sampler::parse_x0;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match parse_x0(&text, "x0.txt") {
        Ok(rows) => assert!(!rows.is_empty() && rows.iter().flatten().all(|v| v.is_finite())),
        Err(e) => assert!(e.to_string().starts_with("x0.txt"), "{e}"),
    }
});
