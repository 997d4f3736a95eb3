//! The natural order of image file names (`img2` before `img10`): image folders are sorted with
//! it, and `sort_by` may panic on a comparison that is not a total order, so it must be one:
//! antisymmetric and transitive on any names.
#![no_main]
use std::cmp::Ordering;

use libfuzzer_sys::fuzz_target;
use posefm::io::dataset::natural_cmp;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    // Six names: every triple is checked (transitivity needs three), 216 per input.
    let names: Vec<&str> = text.split('/').take(6).collect();
    for a in &names {
        assert_eq!(natural_cmp(a, a), Ordering::Equal);
        for b in &names {
            let ab = natural_cmp(a, b);
            assert_eq!(ab, natural_cmp(b, a).reverse(), "{a:?} {b:?}");
            assert_eq!(ab == Ordering::Equal, a == b, "only equal names compare equal: {a:?} {b:?}");
            for c in &names {
                if ab != Ordering::Greater && natural_cmp(b, c) != Ordering::Greater {
                    assert_ne!(natural_cmp(a, c), Ordering::Greater, "{a:?} <= {b:?} <= {c:?}");
                }
            }
        }
    }
    let mut sorted = names.clone();
    sorted.sort_by(|a, b| natural_cmp(a, b));
    assert!(sorted.windows(2).all(|w| natural_cmp(w[0], w[1]) != Ordering::Greater));
});
