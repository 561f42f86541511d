//! Which states share one latent type: the type belongs to the place, the motion to the way
//! the body faces it.
//!
//! A *site* `g` is a set of states with one latent type `z_g`; each state `s` of it sees the
//! type's law in its *frame* `f(s)`, so the outcome model is `T_k(a, f)`. On the grid every
//! state is its own site in the one frame. On the snake a site is a cell and the frame is the
//! heading sector: the four headings of a cell pool their evidence for its terrain, and a
//! slope, fast downhill and slow uphill, is one type whose law depends on the heading.
//! The E-step sums a site's log-likelihoods over its states:
//! `ln p(D_g | z_g = k) = sum_{s in g} sum_a ln p(D_sa | T_k(a, f(s)))`.

use crate::model::{RamError, StateId};
use serde::{Deserialize, Serialize};

/// The site and frame of every state.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Sites {
    site: Vec<u32>,
    frame: Vec<u8>,
    n_sites: usize,
    n_frames: usize,
}

impl Sites {
    /// Every state its own site, one frame (the grid's structure).
    pub fn per_state(n_states: usize) -> Self {
        Sites {
            site: (0..n_states as u32).collect(),
            frame: vec![0; n_states],
            n_sites: n_states,
            n_frames: 1,
        }
    }

    /// Sites and frames given per state; every site and frame index in `0..max + 1` must be
    /// used by some state.
    pub fn new(site: Vec<u32>, frame: Vec<u8>) -> Result<Self, RamError> {
        if site.len() != frame.len() || site.is_empty() {
            return Err(RamError::ShapeMismatch {
                expected: format!("one site and one frame for each of {} states", site.len()),
                got: format!("{} frames", frame.len()),
            });
        }
        let n_sites = *site.iter().max().expect("non-empty") as usize + 1;
        let n_frames = *frame.iter().max().expect("non-empty") as usize + 1;
        let mut used = vec![false; n_sites];
        site.iter().for_each(|&g| used[g as usize] = true);
        if used.contains(&false) {
            return Err(RamError::InvalidModel(
                "a site index without a state".into(),
            ));
        }
        Ok(Sites {
            site,
            frame,
            n_sites,
            n_frames,
        })
    }

    /// The number of states.
    pub fn n_states(&self) -> usize {
        self.site.len()
    }

    /// The number of sites (latent types).
    pub fn n_sites(&self) -> usize {
        self.n_sites
    }

    /// The number of frames.
    pub fn n_frames(&self) -> usize {
        self.n_frames
    }

    /// The site of state `s`.
    #[inline]
    pub fn site(&self, s: usize) -> usize {
        self.site[s] as usize
    }

    /// The frame of state `s`.
    #[inline]
    pub fn frame(&self, s: usize) -> usize {
        self.frame[s] as usize
    }

    /// Whether every state is its own site in one frame.
    pub fn is_per_state(&self) -> bool {
        self.n_frames == 1 && self.n_sites == self.site.len()
    }

    /// The states of every site, in state order.
    pub fn members(&self) -> Vec<Vec<StateId>> {
        let mut out = vec![Vec::new(); self.n_sites];
        for (s, &g) in self.site.iter().enumerate() {
            out[g as usize].push(s as StateId);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sites_group_states_and_refuse_gaps() {
        let s = Sites::new(vec![0, 0, 1, 1], vec![0, 1, 0, 1]).unwrap();
        assert_eq!((s.n_sites(), s.n_frames()), (2, 2));
        assert_eq!(s.members(), vec![vec![0, 1], vec![2, 3]]);
        assert!(!s.is_per_state());
        assert!(Sites::per_state(3).is_per_state());
        assert!(Sites::new(vec![0, 2], vec![0, 0]).is_err());
        assert!(Sites::new(vec![0], vec![0, 0]).is_err());
    }
}
