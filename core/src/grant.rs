//! Flow control between the learner and its actors: the learner grants each actor the chunks
//! it may simulate next, and sends the grants with every weights message (an
//! *announcement*). The learner counts what it holds and what it has granted but not yet
//! heard against a window of `(1 + max_lag)` batches, so a chunk is only simulated when it
//! will arrive in time to be trained on. Because the count is of what the learner actually
//! holds, a chunk dropped as stale or lost leaves room that the next grant fills: the
//! pipeline never stays one chunk short (as a schedule counted in policy versions did), and a
//! surplus drains.
//!
//! Layout (little endian): `b"POFDGRNT"`, format u16, grant count u32, then per grant actor id
//! u32, heard u64, until u64; an FNV-1a 64 checksum of all that; then the weights buffer
//! (which carries its own checksum).

use crate::Error;
use crate::policy::weights::fnv1a;

const MAGIC: &[u8; 8] = b"POFDGRNT";
const FORMAT: u16 = 1;
const GRANT_BYTES: usize = 4 + 8 + 8;
/// Most actors one announcement lists (the learner refuses more, naming the limit).
pub const MAX_GRANTS: usize = 1024;

/// What one actor may simulate: chunks with sequence numbers from `heard` (one past the
/// newest of its chunks the learner has had) up to, not including, `until`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grant {
    pub actor_id: u32,
    pub heard: u64,
    pub until: u64,
}

impl Grant {
    /// Chunks the actor may still send, given the sequence numbers it has sent.
    pub fn room(&self, sent_since_heard: u64) -> u64 {
        (self.until.saturating_sub(self.heard)).saturating_sub(sent_since_heard)
    }
}

/// The longest announcement of a weights buffer of `weights_bytes`, to size a channel.
pub fn max_len(weights_bytes: usize) -> usize {
    MAGIC.len() + 2 + 4 + MAX_GRANTS * GRANT_BYTES + 8 + weights_bytes
}

/// Grants and weights as one message.
pub fn encode(grants: &[Grant], weights: &[u8]) -> Result<Vec<u8>, Error> {
    if grants.len() > MAX_GRANTS {
        return Err(Error::Weights(format!(
            "{} actors: an announcement lists at most {MAX_GRANTS}",
            grants.len()
        )));
    }
    let mut b = Vec::with_capacity(MAGIC.len() + 14 + grants.len() * GRANT_BYTES + weights.len());
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&FORMAT.to_le_bytes());
    b.extend_from_slice(&(grants.len() as u32).to_le_bytes());
    for g in grants {
        b.extend_from_slice(&g.actor_id.to_le_bytes());
        b.extend_from_slice(&g.heard.to_le_bytes());
        b.extend_from_slice(&g.until.to_le_bytes());
    }
    let sum = fnv1a(&b);
    b.extend_from_slice(&sum.to_le_bytes());
    b.extend_from_slice(weights);
    Ok(b)
}

/// The grants and the weights' bytes of an announcement.
pub fn decode(bytes: &[u8]) -> Result<(Vec<Grant>, &[u8]), Error> {
    let bad = |what: String| Error::Weights(format!("announcement: {what}"));
    let head = MAGIC.len() + 2 + 4;
    if bytes.len() < head + 8 || &bytes[..MAGIC.len()] != MAGIC {
        return Err(bad("not a pofd announcement (bad magic)".into()));
    }
    let format = u16::from_le_bytes([bytes[8], bytes[9]]);
    if format != FORMAT {
        return Err(bad(format!("format {format}, this pofd reads {FORMAT}")));
    }
    let n = u32::from_le_bytes(bytes[10..14].try_into().expect("4 bytes")) as usize;
    if n > MAX_GRANTS {
        return Err(bad(format!("{n} grants, at most {MAX_GRANTS}")));
    }
    let end = head + n * GRANT_BYTES;
    if bytes.len() < end + 8 {
        return Err(bad(format!("{} bytes for {n} grants", bytes.len())));
    }
    let sum = u64::from_le_bytes(bytes[end..end + 8].try_into().expect("8 bytes"));
    if fnv1a(&bytes[..end]) != sum {
        return Err(bad("checksum mismatch: corrupt or truncated".into()));
    }
    let grants = bytes[head..end]
        .chunks_exact(GRANT_BYTES)
        .map(|g| Grant {
            actor_id: u32::from_le_bytes(g[..4].try_into().expect("4 bytes")),
            heard: u64::from_le_bytes(g[4..12].try_into().expect("8 bytes")),
            until: u64::from_le_bytes(g[12..].try_into().expect("8 bytes")),
        })
        .collect();
    Ok((grants, &bytes[end + 8..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_announcement_round_trips_and_refuses_damage() {
        let grants = [
            Grant {
                actor_id: 0,
                heard: 5,
                until: 7,
            },
            Grant {
                actor_id: 1001,
                heard: 0,
                until: 1,
            },
        ];
        let bytes = encode(&grants, b"weights").unwrap();
        let (back, weights) = decode(&bytes).unwrap();
        assert_eq!(back, grants);
        assert_eq!(weights, b"weights");
        assert!(bytes.len() <= max_len(7));

        let mut damaged = bytes.clone();
        damaged[16] ^= 1;
        let err = decode(&damaged).unwrap_err().to_string();
        assert!(err.contains("checksum"), "{err}");
        let err = decode(b"POFDW...").unwrap_err().to_string();
        assert!(err.contains("magic"), "{err}");
        let err = decode(&bytes[..40]).unwrap_err().to_string();
        assert!(err.contains("bytes for 2 grants"), "{err}");
        let many = vec![grants[0]; MAX_GRANTS + 1];
        assert!(
            encode(&many, b"")
                .unwrap_err()
                .to_string()
                .contains("at most")
        );
    }

    #[test]
    fn room_counts_what_is_granted_past_what_was_sent() {
        let g = Grant {
            actor_id: 0,
            heard: 10,
            until: 12,
        };
        assert_eq!(g.room(0), 2);
        assert_eq!(g.room(1), 1);
        assert_eq!(g.room(3), 0);
    }
}
