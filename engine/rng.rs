//! The project's one random-number module: SplitMix64 (Steele, Lea and Flood's generator: a
//! Weyl sequence of step 0x9E3779B97F4A7C15 through a 64-bit finaliser). Small, deterministic on
//! every platform, and with no dependency.
//!
//! - [`Rng`]: a stream of draws from a seed (the kernels' test data, the scenes built around
//!   motion, the training material's corruptions, the episodes).
//! - [`mix`], [`hashed_uniform`], [`hashed_normal`]: draws that are a pure function of a key
//!   (seed, a, b, c), for noise that must not depend on the order it is asked for in.

/// SplitMix64's finaliser: a well-mixed 64-bit hash of `z`.
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The Weyl step of SplitMix64.
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// A stream of SplitMix64 draws.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// The stream of `seed`.
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    /// The stream of `seed` XOR `salt`: one seed gives unrelated streams to uses that salt it
    /// differently.
    pub fn salted(seed: u64, salt: u64) -> Self {
        Rng(seed ^ salt)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GAMMA);
        mix(self.0)
    }

    /// Uniform in [lo, hi) in f32 (24 random bits).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }

    /// `n` values uniform in [lo, hi) in f32.
    pub fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }

    /// Uniform in [0, 1) in f64 (53 random bits).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b) in f64.
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }

    /// Uniform integer in [0, n) (0 when n is 0).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n.saturating_sub(1))
    }

    /// True with probability p.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

/// A uniform in [0, 1) that is a function of (seed, a, b, c) alone.
pub fn hashed_uniform(seed: u64, a: u64, b: u64, c: u64) -> f64 {
    let h = mix(seed ^ mix(a.wrapping_add(GAMMA) ^ mix(b.wrapping_mul(0x1000_0000_01B3) ^ mix(c))));
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// A standard normal that is a function of (seed, a, b, c) alone (Box–Muller on two
/// [`hashed_uniform`]s).
pub fn hashed_normal(seed: u64, a: u64, b: u64, c: u64) -> f64 {
    let u1 = hashed_uniform(seed, a, b, 2 * c).max(1e-300);
    let u2 = hashed_uniform(seed, a, b, 2 * c + 1);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64's published first outputs for seed 1234567 (the reference C code's
    /// `next()`), so that the stream is the standard one and does not drift.
    #[test]
    fn the_stream_is_splitmix64() {
        let mut r = Rng::new(1234567);
        let want = [
            6457827717110365317u64,
            3203168211198807973,
            9817491932198370423,
            4593380528125082431,
            16408922859458223821,
        ];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
    }

    #[test]
    fn draws_stay_in_their_ranges() {
        let mut r = Rng::salted(7, 0xABCD);
        for _ in 0..10_000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
            let f = r.uniform(-2.0, 3.0);
            assert!((-2.0..3.0).contains(&f));
            assert!(r.below(5) < 5);
        }
        assert_eq!(r.below(0), 0);
        assert!(!r.chance(0.0) && r.chance(1.0));
        let h = hashed_uniform(1, 2, 3, 4);
        assert_eq!(h, hashed_uniform(1, 2, 3, 4));
        assert_ne!(h, hashed_uniform(1, 2, 3, 5));
    }
}
