//! Differential: a /frames message decoded by the hand-written reader (fast_frame) and by
//! prost + convert must give the same frame, or both an error. The first byte picks N
//! (its low 6 bits) and d (bit 6); the rest is the message.
#![no_main]
use libfuzzer_sys::fuzz_target;
use softjam_schema::fast_frame::agrees_with_prost;

fuzz_target!(|data: &[u8]| {
    let Some((&b, msg)) = data.split_first() else {
        return;
    };
    let radii = vec![1.0; usize::from(b & 0x3f)];
    let r = if b & 0x40 == 0 {
        agrees_with_prost::<2>(msg, &radii)
    } else {
        agrees_with_prost::<3>(msg, &radii)
    };
    if let Err(e) = r {
        panic!("{e}");
    }
});
