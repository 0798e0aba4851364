//! Fixed-length arrays that refuse any other length: serde's `[T; N]` reads the first `N`
//! elements and ignores the rest, so `pad_velocity_m_s = [0, 0, 5]` would silently drop the 5.

use serde::{Deserialize, Deserializer};

fn exact<'de, D: Deserializer<'de>, const N: usize>(v: Vec<f64>) -> Result<[f64; N], D::Error> {
    let got = v.len();
    <[f64; N]>::try_from(v).map_err(|_| {
        serde::de::Error::custom(format!("expected an array of {N} values, got {got}"))
    })
}

/// `[f64; N]` of exactly `N` values.
pub fn array<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
    exact::<D, N>(Vec::<f64>::deserialize(d)?)
}

/// `Option<[f64; N]>` of exactly `N` values when present.
pub fn option_array<'de, D: Deserializer<'de>, const N: usize>(
    d: D,
) -> Result<Option<[f64; N]>, D::Error> {
    Option::<Vec<f64>>::deserialize(d)?
        .map(exact::<D, N>)
        .transpose()
}
