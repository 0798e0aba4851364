//! The JSON writer of `quadd convert`: the bytes `serde_json` writes, without its per-piece
//! `io::Write` calls.
//!
//! A converted message is a few dozen short pieces (a key, a number, a comma). Written through
//! `serde_json`'s `Formatter` into a `Vec`, every piece is one `memcpy` call of a length the
//! compiler does not know, and those calls were the largest single cost of the conversion
//! (13 % of its CPU time on the 100 MB benchmark log, more than the float formatting itself).
//! Here every piece is copied into a slice with fixed-size moves (two overlapping 16-, 8-, 4-
//! or 2-byte copies, [`Json::put`]), and the message is appended to the chunk in one copy.
//!
//! The digits are those of the crates `serde_json` itself calls, so the output is identical by
//! construction and pinned by tests against `serde_json`'s serializer: integers by `itoa`,
//! finite floats by `zmij` (the shortest representation that reads back to the same
//! `f32`/`f64`, as `serde_json::ser::Formatter::write_f32`/`write_f64` do), strings by
//! `serde_json` itself (rare: `char[N]` fields).

/// Longest number [bytes]: `zmij`'s buffer (24; the longest `f64`, e.g.
/// `-2.2250738585072014e-308`, is 24), more than any `i64`/`u64` (20).
pub(crate) const MAX_NUMBER: usize = 24;

/// Longest JSON of one string of `n` bytes: every byte a 6-byte escape (`\u001f`) or an invalid
/// UTF-8 byte replaced by U+FFFD (3 bytes), plus the quotes.
pub(crate) fn max_string(n: usize) -> usize {
    6 * n + 2
}

/// A JSON text being written into a caller's slice, which must be long enough for it (the
/// callers size it from the message definition; a piece that does not fit panics, it is not
/// silently cut).
pub(crate) struct Json<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> Json<'a> {
    /// An empty text at the start of `buf`.
    pub(crate) fn new(buf: &'a mut [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// Bytes written.
    pub(crate) fn len(&self) -> usize {
        self.pos
    }

    /// Appends one byte.
    #[inline]
    pub(crate) fn byte(&mut self, b: u8) {
        self.buf[self.pos] = b;
        self.pos += 1;
    }

    /// Appends `s` with fixed-size moves (lengths up to 32; longer ones by `copy_from_slice`).
    #[inline]
    pub(crate) fn put(&mut self, s: &[u8]) {
        let n = s.len();
        let d = &mut self.buf[self.pos..self.pos + n];
        if n >= 16 {
            if n <= 32 {
                d[..16].copy_from_slice(&s[..16]);
                d[n - 16..].copy_from_slice(&s[n - 16..]);
            } else {
                d.copy_from_slice(s);
            }
        } else if n >= 8 {
            d[..8].copy_from_slice(&s[..8]);
            d[n - 8..].copy_from_slice(&s[n - 8..]);
        } else if n >= 4 {
            d[..4].copy_from_slice(&s[..4]);
            d[n - 4..].copy_from_slice(&s[n - 4..]);
        } else if n >= 2 {
            d[..2].copy_from_slice(&s[..2]);
            d[n - 2..].copy_from_slice(&s[n - 2..]);
        } else if n == 1 {
            d[0] = s[0];
        }
        self.pos += n;
    }

    /// Appends an integer as `serde_json` writes it.
    #[inline]
    pub(crate) fn int<I: itoa::Integer>(&mut self, v: I) {
        let mut b = itoa::Buffer::new();
        self.put(b.format(v).as_bytes());
    }

    /// Appends an `f32` as `serde_json` writes it: the shortest decimal that reads back to the
    /// same `f32`; `null` for NaN and ±∞ (what `serde_json` serializes them as).
    #[inline]
    pub(crate) fn f32(&mut self, v: f32) {
        if v.is_finite() {
            let mut b = zmij::Buffer::new();
            self.put(b.format_finite(v).as_bytes());
        } else {
            self.put(b"null");
        }
    }

    /// Appends an `f64` as `serde_json` writes it (see [`Json::f32`]).
    #[inline]
    pub(crate) fn f64(&mut self, v: f64) {
        if v.is_finite() {
            let mut b = zmij::Buffer::new();
            self.put(b.format_finite(v).as_bytes());
        } else {
            self.put(b"null");
        }
    }

    /// Appends `s` as a JSON string, escaped by `serde_json`.
    pub(crate) fn string(&mut self, s: &str) {
        let mut rest = &mut self.buf[self.pos..];
        let before = rest.len();
        // Cannot fail when the slice is sized for `max_string`; if it were not, the text would
        // be cut, so fail loudly.
        let written = serde_json::to_writer(&mut rest, s);
        assert!(
            written.is_ok(),
            "JSON buffer too small for a string of {} bytes",
            s.len()
        );
        self.pos += before - rest.len();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ours(f: impl FnOnce(&mut Json<'_>)) -> String {
        let mut buf = vec![0u8; 4096];
        let mut j = Json::new(&mut buf);
        f(&mut j);
        let n = j.len();
        String::from_utf8(buf[..n].to_vec()).unwrap()
    }

    /// xorshift64*: bit patterns covering every exponent, subnormals, NaN payloads and ±∞.
    fn bits(seed: u64) -> impl Iterator<Item = u64> {
        let mut x = seed;
        std::iter::repeat_with(move || {
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            x.wrapping_mul(0x2545_F491_4F6C_DD1D)
        })
    }

    #[test]
    fn floats_are_serde_json_s_and_read_back_to_the_same_value() {
        let special_f32 = [
            0.0,
            -0.0,
            f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            f32::EPSILON,
            1e-45,
            0.1,
            -0.2,
            1.5,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        let f32s = special_f32
            .into_iter()
            .chain(bits(7).take(200_000).map(|b| f32::from_bits(b as u32)));
        for v in f32s {
            let s = ours(|j| j.f32(v));
            // THEN the bytes are serde_json's for the same value (null for NaN and ±∞) ...
            assert_eq!(
                s,
                serde_json::to_string(&v).unwrap(),
                "{v:e} ({:#x})",
                v.to_bits()
            );
            // ... and a finite value reads back to the same f32 (the shortest round trip).
            if v.is_finite() {
                let back: f64 = s.parse().unwrap();
                assert_eq!((back as f32).to_bits(), v.to_bits(), "{s}");
            }
        }
        let special_f64 = [
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            5e-324,
            -2.225_073_858_507_201_4e-308,
            0.1,
            f64::from(0.1f32),
            f64::NAN,
            f64::INFINITY,
        ];
        let f64s = special_f64
            .into_iter()
            .chain(bits(11).take(200_000).map(f64::from_bits));
        for v in f64s {
            let s = ours(|j| j.f64(v));
            assert_eq!(
                s,
                serde_json::to_string(&v).unwrap(),
                "{v:e} ({:#x})",
                v.to_bits()
            );
            assert!(s.len() <= MAX_NUMBER, "{s}");
            if v.is_finite() {
                let back: f64 = s.parse().unwrap();
                assert_eq!(back.to_bits(), v.to_bits(), "{s}");
            }
        }
    }

    #[test]
    fn integers_are_serde_json_s() {
        for b in bits(3).take(50_000) {
            assert_eq!(ours(|j| j.int(b)), serde_json::to_string(&b).unwrap());
            let i = b as i64;
            assert_eq!(ours(|j| j.int(i)), serde_json::to_string(&i).unwrap());
            let i = b as i16;
            assert_eq!(ours(|j| j.int(i)), serde_json::to_string(&i).unwrap());
        }
        for v in [0u64, 9, 10, 99, 100, u64::MAX] {
            assert_eq!(ours(|j| j.int(v)), v.to_string());
        }
        assert_eq!(ours(|j| j.int(i64::MIN)), i64::MIN.to_string());
        assert_eq!(ours(|j| j.int(u8::MAX)), "255");
    }

    #[test]
    fn pieces_of_every_length_are_copied_whole() {
        let src: Vec<u8> = (0..100u8).map(|k| b'a' + k % 26).collect();
        for n in 0..=src.len() {
            // After a prefix, so the copies land at unaligned offsets too.
            let s = ours(|j| {
                j.byte(b'[');
                j.put(&src[..n]);
                j.byte(b']');
            });
            assert_eq!(s.as_bytes(), [b"[", &src[..n], b"]"].concat(), "{n}");
        }
    }

    #[test]
    fn strings_are_escaped_as_serde_json_does_within_their_bound() {
        let worst = "\u{1f}".repeat(50);
        for s in ["", "step 1: all good", "a\"b\\c\n\t", "ü€", worst.as_str()] {
            let got = ours(|j| j.string(s));
            assert_eq!(got, serde_json::to_string(s).unwrap());
            assert!(got.len() <= max_string(s.len()));
        }
        let lossy = String::from_utf8_lossy(&[0xFF; 10]).into_owned();
        assert!(ours(|j| j.string(&lossy)).len() <= max_string(10));
    }
}
