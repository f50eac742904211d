//! f32 buffers as little-endian bytes, the way the checkpoint sections store parameters and
//! moments (Adam's state, the discriminator's network, the off-policy networks and replay).

/// Appends `v` to `b`, 4 bytes a value.
pub fn put_f32s(b: &mut Vec<u8>, v: &[f32]) {
    v.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
}

/// The values of `raw`, 4 bytes each (a trailing partial value is not read).
pub fn f32s(raw: &[u8]) -> Vec<f32> {
    raw.chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
        .collect()
}
