//! The gait table: per-leg phase offsets of the tripod, ripple and wave gaits.
//!
//! | gait   | duty factor β | feet down | cycle T_c | stance β·T_c | swing order (global phase at lift-off) |
//! |--------|---------------|-----------|-----------|--------------|-----------------------------------------|
//! | tripod | 1/2           | ≥ 3       | T         | T/2          | legs 2,4,6 at 0; legs 1,3,5 at 1/2      |
//! | ripple | 2/3           | ≥ 4       | 3T/2      | T            | L-rear 0, R-front 1/6, L-mid 1/3, R-rear 1/2, L-front 2/3, R-mid 5/6 |
//! | wave   | 5/6           | ≥ 5       | 3T        | 5T/2         | L-rear 0, L-mid 1/6, L-front 1/3, R-rear 1/2, R-mid 2/3, R-front 5/6 |
//!
//! Every gait swings a foot for T/2 (the thesis's tripod swing), so the lift and placement
//! times T_e fit the same way in all of them; the cycle is `T_c = (T/2)/(1 − β)`. The gait
//! itself ([`Gait`]: duty factor, fewest feet down) is the message crate's; which leg lifts
//! when is this table's.

use shm_types::Gait;

use crate::LEGS;

/// Global phase (fraction of the cycle) at which each leg lifts off in `gait`, given each
/// leg's place on the body (`LegPlace`).
pub(crate) fn swing_starts(gait: Gait, places: &[LegPlace; LEGS]) -> [f64; LEGS] {
    core::array::from_fn(|i| {
        let LegPlace { left, rank } = places[i];
        // rank: 0 front, 1 middle, 2 rear.
        let back_to_front = f64::from(2 - rank);
        match gait {
            // Legs 1,3,5 (index 0,2,4) and 2,4,6 alternate around the body.
            Gait::Tripod => {
                if i % 2 == 0 {
                    0.5
                } else {
                    0.0
                }
            }
            Gait::Ripple => {
                let s = back_to_front / 3.0;
                if left {
                    s
                } else {
                    (s + 0.5).fract()
                }
            }
            Gait::Wave => {
                let s = back_to_front / 6.0;
                if left {
                    s
                } else {
                    s + 0.5
                }
            }
        }
    })
}

/// Where a leg sits on the body, derived from its default foot point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct LegPlace {
    /// On the left side (y > 0).
    pub(crate) left: bool,
    /// 0 front, 1 middle, 2 rear on its side.
    pub(crate) rank: u8,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default layout: legs 1..6 counter-clockwise from front-left.
    pub(crate) const PLACES: [LegPlace; LEGS] = [
        LegPlace {
            left: true,
            rank: 0,
        },
        LegPlace {
            left: true,
            rank: 1,
        },
        LegPlace {
            left: true,
            rank: 2,
        },
        LegPlace {
            left: false,
            rank: 2,
        },
        LegPlace {
            left: false,
            rank: 1,
        },
        LegPlace {
            left: false,
            rank: 0,
        },
    ];

    fn feet_down_at(g: Gait, phase: f64) -> usize {
        let starts = swing_starts(g, &PLACES);
        let swing = 1.0 - g.duty_factor();
        starts
            .iter()
            .filter(|&&s| {
                let since = (phase - s).rem_euclid(1.0);
                since >= swing
            })
            .count()
    }

    #[test]
    fn feet_down_never_below_the_table() {
        for &g in Gait::ALL {
            for k in 0..600 {
                let phase = (f64::from(k) + 0.5) / 600.0;
                assert!(
                    feet_down_at(g, phase) >= g.min_feet_down(),
                    "{g} at {phase}"
                );
            }
        }
    }

    #[test]
    fn ripple_never_swings_neighbours() {
        let starts = swing_starts(Gait::Ripple, &PLACES);
        for k in 0..600 {
            let phase = (f64::from(k) + 0.5) / 600.0;
            let swinging: Vec<usize> = (0..LEGS)
                .filter(|&i| (phase - starts[i]).rem_euclid(1.0) < 1.0 / 3.0)
                .collect();
            assert_eq!(swinging.len(), 2);
            let (a, b) = (swinging[0], swinging[1]);
            let around = (a + LEGS - b) % LEGS;
            assert!(
                around != 1 && around != LEGS - 1,
                "neighbours {a} {b} swing together"
            );
        }
    }
}
