//! Text (ASCII bytes, appended to a `Vec<u8>`) without `core::fmt` for the hot path of `decode` (one line per frame): numbers written
//! byte for byte as `{}` / `{:02X}` / `{:08X}` / `{:>8X}` write them, proven equal by the tests
//! below (random values) and by `decoder`'s tests (every message, random payloads).

/// Powers of ten exact in f64 (10^0 ..= 10^17; 10^22 is the last exact one).
const POW10: [f64; 18] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17,
];

/// Largest integer below which every integer is an exact f64.
const EXACT_INT: f64 = 9_007_199_254_740_992.0; // 2^53

/// Append `n` in decimal (as `{n}`).
pub fn push_u64(out: &mut Vec<u8>, mut n: u64) {
    let mut buf = [0u8; 20];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    push_ascii(out, &buf[i..]);
}

/// Append `n` as upper-case hex, left-padded with `pad` to `width` characters (as
/// `{n:0width$X}` with `pad` b'0', `{n:>width$X}` with b' ').
pub fn push_hex(out: &mut Vec<u8>, n: u64, width: usize, pad: u8) {
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    let mut buf = [0u8; 16];
    let mut i = buf.len();
    let mut m = n;
    loop {
        i -= 1;
        buf[i] = HEX[(m & 0xF) as usize];
        m >>= 4;
        if m == 0 {
            break;
        }
    }
    let digits = buf.len() - i;
    for _ in digits..width {
        out.push(pad);
    }
    push_ascii(out, &buf[i..]);
}

fn push_ascii(out: &mut Vec<u8>, bytes: &[u8]) {
    out.extend_from_slice(bytes);
}

/// Append `v` exactly as `{v}` (`Display`: the shortest decimal that reads back as `v`, never
/// an exponent) writes it.
///
/// Fast path: the first `k` (0..=17 decimals) at which `n = round(v * 10^k)` reads back, i.e.
/// `n / 10^k == v` (`n` and `10^k` exact, so the division is the correctly rounded reading of
/// the decimal `n e-k`), where the doubles that round to `v` span less than half of `10^-k`:
/// then `n e-k` is the only decimal with `k` or fewer decimals that reads back as `v`, so it is
/// the shortest (trailing zeros dropped). Anything else (non-finite, |v| >= 2^53 / 10^k, no
/// such `k`) goes through `core::fmt`.
pub fn push_f64(out: &mut Vec<u8>, v: f64) {
    if !push_f64_fast(out, v) {
        use std::io::Write as _;
        // Writing to a Vec cannot fail.
        let _ = write!(out, "{v}");
    }
}

fn push_f64_fast(out: &mut Vec<u8>, v: f64) -> bool {
    if !v.is_finite() {
        return false;
    }
    let a = v.abs();
    // Distance to the next double up: the doubles that round to `a` span at most this.
    let ulp = f64::from_bits(a.to_bits() + 1) - a;
    for (k, &p) in POW10.iter().enumerate() {
        let scaled = a * p;
        if scaled >= EXACT_INT {
            return false;
        }
        // The nearest integer (`scaled` >= 0; no libm call): only a candidate, checked below.
        let n = (scaled + 0.5) as u64 as f64;
        if n / p == a {
            if ulp * p > 0.25 {
                return false;
            }
            if v.is_sign_negative() {
                out.push(b'-');
            }
            let n = n as u64;
            let unit = 10u64.pow(k as u32);
            push_u64(out, n / unit);
            let mut frac = n % unit;
            if frac != 0 {
                let mut digits = k;
                while frac.is_multiple_of(10) {
                    frac /= 10;
                    digits -= 1;
                }
                out.push(b'.');
                let mut buf = [b'0'; 18];
                for slot in buf[..digits].iter_mut().rev() {
                    *slot = b'0' + (frac % 10) as u8;
                    frac /= 10;
                }
                push_ascii(out, &buf[..digits]);
            }
            return true;
        }
    }
    false
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn f64_text(v: f64) -> String {
        let mut s = Vec::new();
        push_f64(&mut s, v);
        String::from_utf8(s).unwrap()
    }

    /// A xorshift stream (no dependency, repeatable).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
    }

    #[test]
    fn floats_print_as_display_does() {
        let mut cases = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            0.1,
            0.2 + 0.1,
            3.743_800_000_000_000_2,
            12.565,
            4213.5,
            99.852_984_2,
            1e-7,
            1e-20,
            123_456_789.123,
            9_007_199_254_740_991.0,
            9_007_199_254_740_992.0,
            1e22,
            1e300,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        for _ in 0..300_000 {
            let x = rng.next();
            // Arbitrary doubles of every magnitude.
            cases.push(f64::from_bits(x));
            // What a decoder makes: raw * factor + offset with decimal factors and offsets.
            let raw = (x >> 11) >> (x % 53);
            let factor = [
                1.0, 0.5, 0.1, 0.125, 0.001, 0.05, 1e-7, 0.0001, 0.03125, 0.4,
            ][(x >> 3) as usize % 10];
            let offset = [0.0, -125.0, -40.0, -1_000.0, -3.2, -8_031.875][(x >> 7) as usize % 6];
            cases.push(raw as f64 * factor + offset);
            cases.push(raw as f64 / (1.0 / factor) + offset);
            // Short decimals.
            let digits = (x % 1_000_000_000) as f64;
            cases.push(digits / POW10[(x >> 40) as usize % 12]);
            cases.push(-digits * POW10[(x >> 44) as usize % 8]);
        }
        for v in cases {
            assert_eq!(f64_text(v), format!("{v}"), "bits {:#x}", v.to_bits());
        }
    }

    #[test]
    fn integers_print_as_core_fmt_does() {
        let mut rng = Rng(0x2545_F491_4F6C_DD1D);
        let mut cases = vec![0, 1, 9, 10, 15, 16, 255, 0x7FF, 0x1FFF_FFFF, u64::MAX];
        for _ in 0..100_000 {
            let x = rng.next();
            cases.push(x >> (x % 64));
        }
        for n in cases {
            let mut s = Vec::new();
            push_u64(&mut s, n);
            assert_eq!(s, format!("{n}").as_bytes());
            for (width, pad) in [(2, b'0'), (8, b'0'), (8, b' '), (0, b'0')] {
                let mut h = Vec::new();
                push_hex(&mut h, n, width, pad);
                let h = String::from_utf8(h).unwrap();
                let want = if pad == b'0' {
                    format!("{n:0width$X}")
                } else {
                    format!("{n:>width$X}")
                };
                assert_eq!(h, want, "{n} {width}");
            }
        }
    }
}
