//! Model inputs from sample data, normalised as the contract says.

use super::contract::Contract;

/// Writes an interleaved `h × w × 3` RGB8 image as normalised CHW floats into `out`.
pub fn rgb_chw(px: &[u8], contract: &Contract, out: &mut [f32]) {
    let hw = px.len() / 3;
    for (c, name) in ["rgb_r", "rgb_g", "rgb_b"].iter().enumerate() {
        let m = contract.moments(name);
        let (mean, std) = (m.mean, m.std);
        let plane = &mut out[c * hw..(c + 1) * hw];
        for (o, p) in plane.iter_mut().zip(px.chunks_exact(3)) {
            *o = ((p[c] as f64 - mean) / std) as f32;
        }
    }
}

/// Writes a range image (metres, 0 = no return) normalised into `out`: cells without a
/// return stay 0, as in training.
pub fn range(values: &[f32], contract: &Contract, out: &mut [f32]) {
    let m = contract.moments("range");
    let (mean, std) = (m.mean, m.std);
    for (o, &v) in out.iter_mut().zip(values) {
        *o = if v > 0.0 {
            ((v as f64 - mean) / std) as f32
        } else {
            0.0
        };
    }
}
