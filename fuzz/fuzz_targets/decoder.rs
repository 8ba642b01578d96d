//! The board-protocol decoder on arbitrary bytes, in arbitrary chunks: it must never panic,
//! and every frame it accepts must re-encode to the same bytes it came from.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rehab_board_protocol::{encode, Decoder, MAX_FRAME};

fuzz_target!(|data: &[u8]| {
    let Some((&split, rest)) = data.split_first() else { return };
    let chunk = usize::from(split).max(1);
    let mut decoder = Decoder::new();
    let mut frames = Vec::new();
    for c in rest.chunks(chunk) {
        decoder.feed(c, |f| {
            if let Ok(frame) = f {
                frames.push(frame);
            }
        });
    }
    for f in frames {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(f.sequence, &f.message, &mut buf);
        let mut again = Decoder::new();
        let mut back = Vec::new();
        again.feed(&buf[..n], |g| back.push(g));
        assert_eq!(back, vec![Ok(f)]);
    }
});
