//! A deterministic split of the sessions among `N` ingest workers (`mumi ingest --shard I/N`):
//! worker `I` ingests the sessions whose id falls in its shard. The id is the hash of the
//! session's bytes, so the split is the same on every machine whatever the paths the sources
//! are mounted at, two copies of one session fall to one worker, and the shards together
//! are every session exactly once. A Slurm array (`SLURM_ARRAY_TASK_ID`) or a Kubernetes
//! indexed Job (`JOB_COMPLETION_INDEX`) runs the workers from one command line.

use std::str::FromStr;

use crate::error::Error;

/// What a spec outside the range is told.
const RANGE: &str = "needs 0 <= I < N (shards are numbered from 0)";

/// Shard `index` of `count` (0 ≤ index < count); [`Shard::ALL`] is the whole set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This worker's shard, from 0.
    pub index: u32,
    /// Shards in all, at least 1.
    pub count: u32,
}

impl Shard {
    /// One shard holding every session (no split). The default.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`; an error naming the spec unless 0 ≤ index < count.
    pub fn new(index: u32, count: u32) -> Result<Self, Error> {
        if count == 0 || index >= count {
            return Err(Error::Shard {
                spec: format!("{index}/{count}"),
                reason: RANGE.into(),
            });
        }
        Ok(Shard { index, count })
    }

    /// Whether the session `session_id` (its content hash, hex) is this shard's: the id's
    /// first 16 hex digits as an integer, modulo `count`. An id that is not hex (none that
    /// ingest makes) is hashed first, so every id falls in exactly one shard.
    pub fn owns(&self, session_id: &str) -> bool {
        if self.count == 1 {
            return true;
        }
        let head: String = session_id.chars().take(16).collect();
        let key = match u64::from_str_radix(&head, 16) {
            Ok(k) if !head.is_empty() => k,
            _ => {
                let h = blake3::hash(session_id.as_bytes());
                let mut b = [0u8; 8];
                b.copy_from_slice(&h.as_bytes()[..8]);
                u64::from_le_bytes(b)
            }
        };
        key % u64::from(self.count) == u64::from(self.index)
    }
}

impl Default for Shard {
    fn default() -> Self {
        Shard::ALL
    }
}

impl FromStr for Shard {
    type Err = Error;

    /// `I/N`, e.g. `0/4` … `3/4`.
    fn from_str(spec: &str) -> Result<Self, Error> {
        let bad = |reason: &str| Error::Shard {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let (i, n) = spec
            .split_once('/')
            .ok_or_else(|| bad("expected I/N, e.g. 0/4"))?;
        let index = i
            .trim()
            .parse()
            .map_err(|_| bad("I is not a whole number"))?;
        let count = n
            .trim()
            .parse()
            .map_err(|_| bad("N is not a whole number"))?;
        Shard::new(index, count).map_err(|_| bad(RANGE))
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(n: usize) -> Vec<String> {
        (0..n)
            .map(|i| blake3::hash(format!("session {i}").as_bytes()).to_hex()[..20].to_string())
            .collect()
    }

    /// Every id falls in exactly one of N shards, for several N, and the shards are about
    /// equal (binomial spread: within 5 standard deviations of 1000 / N).
    #[test]
    fn every_session_falls_in_exactly_one_shard() {
        let ids = ids(1000);
        for n in [1u32, 2, 3, 4, 7] {
            let shards: Vec<Shard> = (0..n).map(|i| Shard::new(i, n).unwrap()).collect();
            let mut sizes = vec![0usize; n as usize];
            for id in &ids {
                let owners: Vec<usize> = (0..n as usize).filter(|&i| shards[i].owns(id)).collect();
                assert_eq!(owners.len(), 1, "{id} in shards {owners:?} of {n}");
                sizes[owners[0]] += 1;
            }
            let p = 1.0 / f64::from(n);
            let (mean, sd) = (1000.0 * p, (1000.0 * p * (1.0 - p)).sqrt());
            for s in sizes {
                assert!(
                    (s as f64 - mean).abs() <= 5.0 * sd + 1e-9,
                    "{s} of 1000 in 1/{n}"
                );
            }
        }
        // Not hex: still exactly one shard.
        let odd = "not-a-hex-id";
        let four: Vec<Shard> = (0..4).map(|i| Shard::new(i, 4).unwrap()).collect();
        assert_eq!(four.iter().filter(|s| s.owns(odd)).count(), 1);
    }

    /// `I/N` parses; anything else is refused with the spec in the message.
    #[test]
    fn shard_specs_parse_or_name_what_is_wrong() {
        assert_eq!(
            "2/4".parse::<Shard>().unwrap(),
            Shard { index: 2, count: 4 }
        );
        assert_eq!(" 0 / 1 ".parse::<Shard>().unwrap(), Shard::ALL);
        assert_eq!(Shard::new(3, 8).unwrap().to_string(), "3/8");
        for bad in ["4/4", "1/0", "-1/4", "a/4", "1/b", "3", ""] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains(&format!("{bad:?}")), "{bad}: {e}");
        }
    }
}
