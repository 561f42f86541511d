//! The outcome of the snake MDP: a relocation in the body frame, one of 27.

use crate::model::OutcomeId;

/// Number of outcomes: 3 forward x 3 lateral x 3 turn.
pub const N_OUTCOMES: usize = 27;

/// A relocation in the body frame: each component in `{-1, 0, +1}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Relocation {
    /// Cells along the heading.
    pub forward: i8,
    /// Cells to the left of the heading.
    pub lateral: i8,
    /// Heading sectors counter-clockwise.
    pub turn: i8,
}

impl Relocation {
    /// The outcome index `9 (f + 1) + 3 (l + 1) + (t + 1)`.
    pub fn index(self) -> OutcomeId {
        (9 * (self.forward + 1) + 3 * (self.lateral + 1) + (self.turn + 1)) as OutcomeId
    }

    /// The relocation of an outcome index (`o < 27`).
    pub fn from_index(o: OutcomeId) -> Self {
        let o = o as i8;
        Relocation {
            forward: o / 9 - 1,
            lateral: (o / 3) % 3 - 1,
            turn: o % 3 - 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcome_index_round_trips() {
        for o in 0..N_OUTCOMES as OutcomeId {
            assert_eq!(Relocation::from_index(o).index(), o);
        }
        let still = Relocation {
            forward: 0,
            lateral: 0,
            turn: 0,
        };
        assert_eq!(still.index(), 13);
    }
}
