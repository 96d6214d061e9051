//! The gait table: duty factor and per-leg phase offsets of the tripod, ripple and wave gaits.

use core::fmt;
use core::str::FromStr;

use crate::LEGS;

/// Gait pattern.
///
/// | gait   | duty factor β | feet down | cycle T_c | stance β·T_c | swing order (global phase at lift-off) |
/// |--------|---------------|-----------|-----------|--------------|-----------------------------------------|
/// | tripod | 1/2           | ≥ 3       | T         | T/2          | legs 2,4,6 at 0; legs 1,3,5 at 1/2      |
/// | ripple | 2/3           | ≥ 4       | 3T/2      | T            | L-rear 0, R-front 1/6, L-mid 1/3, R-rear 1/2, L-front 2/3, R-mid 5/6 |
/// | wave   | 5/6           | ≥ 5       | 3T        | 5T/2         | L-rear 0, L-mid 1/6, L-front 1/3, R-rear 1/2, R-mid 2/3, R-front 5/6 |
///
/// Every gait swings a foot for T/2 (the thesis's tripod swing), so the lift and placement
/// times T_e fit the same way in all of them; the cycle is `T_c = (T/2)/(1 − β)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum GaitKind {
    /// Two alternating sets {1,3,5} and {2,4,6} (thesis 6.3).
    #[default]
    Tripod,
    /// Two legs swing at a time, never neighbours; each side is a back-to-front wave, the
    /// sides half a cycle apart.
    Ripple,
    /// One leg swings at a time: back to front on the left, then on the right.
    Wave,
}

impl GaitKind {
    /// All gaits, in table order.
    pub const ALL: [GaitKind; 3] = [GaitKind::Tripod, GaitKind::Ripple, GaitKind::Wave];

    /// Duty factor β: the fraction of the cycle each foot is on the ground.
    pub fn duty_factor(self) -> f64 {
        match self {
            GaitKind::Tripod => 1.0 / 2.0,
            GaitKind::Ripple => 2.0 / 3.0,
            GaitKind::Wave => 5.0 / 6.0,
        }
    }

    /// Fewest feet on the ground at any time.
    pub fn min_feet_down(self) -> usize {
        match self {
            GaitKind::Tripod => 3,
            GaitKind::Ripple => 4,
            GaitKind::Wave => 5,
        }
    }

    /// The name used on the command line and in the teleop protocol.
    pub fn as_str(self) -> &'static str {
        match self {
            GaitKind::Tripod => "tripod",
            GaitKind::Ripple => "ripple",
            GaitKind::Wave => "wave",
        }
    }

    /// Global phase (fraction of the cycle) at which each leg lifts off, given each leg's
    /// place on the body (`LegPlace`).
    pub(crate) fn swing_starts(self, places: &[LegPlace; LEGS]) -> [f64; LEGS] {
        core::array::from_fn(|i| {
            let LegPlace { left, rank } = places[i];
            // rank: 0 front, 1 middle, 2 rear.
            let back_to_front = f64::from(2 - rank);
            match self {
                // Legs 1,3,5 (index 0,2,4) and 2,4,6 alternate around the body.
                GaitKind::Tripod => {
                    if i % 2 == 0 {
                        0.5
                    } else {
                        0.0
                    }
                }
                GaitKind::Ripple => {
                    let s = back_to_front / 3.0;
                    if left {
                        s
                    } else {
                        (s + 0.5).fract()
                    }
                }
                GaitKind::Wave => {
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
}

impl fmt::Display for GaitKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A gait name other than `tripod`, `ripple` or `wave`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct UnknownGait;

impl fmt::Display for UnknownGait {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("unknown gait (expected tripod, ripple or wave)")
    }
}

impl std::error::Error for UnknownGait {}

impl FromStr for GaitKind {
    type Err = UnknownGait;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "tripod" => Ok(GaitKind::Tripod),
            "ripple" => Ok(GaitKind::Ripple),
            "wave" => Ok(GaitKind::Wave),
            _ => Err(UnknownGait),
        }
    }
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

    fn feet_down_at(g: GaitKind, phase: f64) -> usize {
        let starts = g.swing_starts(&PLACES);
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
        for g in GaitKind::ALL {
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
        let starts = GaitKind::Ripple.swing_starts(&PLACES);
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

    #[test]
    fn names_round_trip() {
        for g in GaitKind::ALL {
            assert_eq!(g.as_str().parse::<GaitKind>(), Ok(g));
        }
        assert_eq!("gallop".parse::<GaitKind>(), Err(UnknownGait));
    }
}
