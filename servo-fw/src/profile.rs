//! Motion profiles of thesis 2.4.2 (eq. 2.3–2.12): the path of the set point from the start
//! position `x0` to the target `x1` over the move duration `T`.
//!
//! | profile | path | conditions | coefficients |
//! |---|---|---|---|
//! | 0 linear | `x0 + c1 t` | p(0)=x0, p(T)=x1 | `c1 = (x1-x0)/T` (2.3, 2.4) |
//! | 1 quadratic | `x0 + c1 t + c2 t²` | also p'(T)=0 | `c2 = (x0-x1)/T²`, `c1 = -2 c2 T` (2.5–2.8) |
//! | 2 cubic | `x0 + c2 t² + c3 t³` | also p'(0)=0 | `c3 = 2(x0-x1)/T³`, `c2 = -3/2 T c3` (2.9–2.12) |
//!
//! Positions are angles in radians, time in seconds. Before the start the path holds `x0`,
//! after `T` it holds `x1`. The acceleration is a pair of Dirac impulses for profile 0, a
//! constant for profile 1 and a linear ramp for profile 2 (thesis fig. 2.6); profile 2 loads
//! the gearbox least.
//!
//! How `T` is chosen is the firmware's business ([`crate::servo`]): the interval between the
//! last two target writes, clamped to a configured range.

/// Which motion profile a move follows (register 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[repr(u8)]
pub enum ProfileKind {
    /// 0: straight line, constant speed, speed jumps at both ends.
    #[default]
    Linear = 0,
    /// 1: quadratic, zero speed at the target.
    Quadratic = 1,
    /// 2: cubic, zero speed at the start and at the target.
    Cubic = 2,
}

impl ProfileKind {
    /// The profile for a register value, `None` above 2.
    pub const fn from_u8(value: u8) -> Option<Self> {
        match value {
            0 => Some(Self::Linear),
            1 => Some(Self::Quadratic),
            2 => Some(Self::Cubic),
            _ => None,
        }
    }
}

/// One move: a polynomial path `p(t) = x0 + c1 t + c2 t² + c3 t³` for `t` in `[0, T]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    kind: ProfileKind,
    x0: f32,
    x1: f32,
    duration_s: f32,
    c: [f32; 3],
}

impl Move {
    /// A move from `x0` to `x1` (rad) of `duration_s` seconds following `kind`.
    ///
    /// A duration that is not finite or not positive, or non-finite positions, give a move
    /// that is already at its end: it holds `x1` (or `x0` if `x1` is not finite, or 0 if
    /// neither is).
    pub fn new(kind: ProfileKind, x0: f32, x1: f32, duration_s: f32) -> Self {
        let (x0, x1) = match (x0.is_finite(), x1.is_finite()) {
            (true, true) => (x0, x1),
            (false, true) => (x1, x1),
            (true, false) => (x0, x0),
            (false, false) => (0.0, 0.0),
        };
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Self::hold(x1);
        }
        let t = duration_s;
        let c = match kind {
            // eq. 2.4
            ProfileKind::Linear => [(x1 - x0) / t, 0.0, 0.0],
            // eq. 2.8, 2.7
            ProfileKind::Quadratic => {
                let c2 = (x0 - x1) / (t * t);
                [-2.0 * c2 * t, c2, 0.0]
            }
            // eq. 2.10, 2.11, 2.12
            ProfileKind::Cubic => {
                let c3 = 2.0 * (x0 - x1) / (t * t * t);
                [0.0, -1.5 * t * c3, c3]
            }
        };
        if c.iter().all(|v| v.is_finite()) {
            Self {
                kind,
                x0,
                x1,
                duration_s,
                c,
            }
        } else {
            Self::hold(x1)
        }
    }

    /// A move that holds `x` (zero duration).
    pub fn hold(x: f32) -> Self {
        let x = if x.is_finite() { x } else { 0.0 };
        Self {
            kind: ProfileKind::Linear,
            x0: x,
            x1: x,
            duration_s: 0.0,
            c: [0.0; 3],
        }
    }

    /// The profile followed.
    pub const fn kind(&self) -> ProfileKind {
        self.kind
    }

    /// Start position, rad.
    pub const fn start(&self) -> f32 {
        self.x0
    }

    /// Target position, rad.
    pub const fn target(&self) -> f32 {
        self.x1
    }

    /// Duration `T`, s (0 for a hold).
    pub const fn duration_s(&self) -> f32 {
        self.duration_s
    }

    /// Coefficients `[c1, c2, c3]` of eq. 2.3–2.12.
    pub const fn coefficients(&self) -> [f32; 3] {
        self.c
    }

    /// Whether the path has reached the target at time `t_s` after the start.
    pub fn is_finished(&self, t_s: f32) -> bool {
        t_s.is_nan() || t_s >= self.duration_s
    }

    /// Set-point position at `t_s` seconds after the start, rad. Holds `x0` before 0 and
    /// `x1` from `T` on; a NaN time counts as finished.
    pub fn position(&self, t_s: f32) -> f32 {
        if self.is_finished(t_s) {
            return self.x1;
        }
        let t = t_s.max(0.0);
        let [c1, c2, c3] = self.c;
        self.x0 + t * (c1 + t * (c2 + t * c3))
    }

    /// Set-point acceleration at `t_s`, rad/s²: the second derivative on `[0, T)`, 0 outside
    /// it (profile 0's Dirac impulses at the ends are not represented: 0).
    pub fn acceleration(&self, t_s: f32) -> f32 {
        if !(t_s >= 0.0 && t_s < self.duration_s) {
            return 0.0;
        }
        let [_, c2, c3] = self.c;
        2.0 * c2 + 6.0 * t_s * c3
    }

    /// Set-point speed at `t_s`, rad/s: the derivative of the polynomial on `[0, T]`
    /// (both ends included, so the boundary conditions can be checked), 0 outside it.
    pub fn velocity(&self, t_s: f32) -> f32 {
        if !(t_s >= 0.0 && t_s <= self.duration_s) {
            return 0.0;
        }
        let [c1, c2, c3] = self.c;
        c1 + t_s * (2.0 * c2 + 3.0 * t_s * c3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const X0: f32 = 1.2;
    const X1: f32 = 2.9;
    const T: f32 = 0.25;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-5 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn linear_boundary_conditions() {
        let m = Move::new(ProfileKind::Linear, X0, X1, T);
        assert!(close(m.position(0.0), X0) && close(m.position(T), X1));
        let c1 = (X1 - X0) / T; // eq. 2.4
        assert!(close(m.velocity(0.0), c1) && close(m.velocity(T), c1));
        assert!(close(m.position(T / 2.0), (X0 + X1) / 2.0));
    }

    #[test]
    fn quadratic_boundary_conditions() {
        let m = Move::new(ProfileKind::Quadratic, X0, X1, T);
        assert!(close(m.position(0.0), X0) && close(m.position(T), X1));
        assert!(m.velocity(T).abs() < 1e-4, "p'(T) = 0 (eq. 2.6)");
        let [c1, c2, c3] = m.coefficients();
        assert!(close(c2, (X0 - X1) / (T * T)) && close(c1, -2.0 * c2 * T) && c3 == 0.0);
        assert!(close(m.velocity(0.0), 2.0 * (X1 - X0) / T));
    }

    #[test]
    fn cubic_boundary_conditions() {
        let m = Move::new(ProfileKind::Cubic, X0, X1, T);
        assert!(close(m.position(0.0), X0) && close(m.position(T), X1));
        assert!(m.velocity(0.0).abs() < 1e-4, "p'(0) = 0 (eq. 2.10)");
        assert!(m.velocity(T).abs() < 1e-4, "p'(T) = 0");
        let [c1, c2, c3] = m.coefficients();
        assert!(c1 == 0.0 && close(c3, 2.0 * (X0 - X1) / (T * T * T)) && close(c2, -1.5 * T * c3));
        assert!(
            close(m.position(T / 2.0), (X0 + X1) / 2.0),
            "symmetric about the middle"
        );
        assert!(
            close(m.velocity(T / 2.0), 1.5 * (X1 - X0) / T),
            "peak speed 1.5 x mean"
        );
    }

    #[test]
    fn holds_outside_the_move_and_is_monotonic() {
        for kind in [
            ProfileKind::Linear,
            ProfileKind::Quadratic,
            ProfileKind::Cubic,
        ] {
            let m = Move::new(kind, X1, X0, T); // downwards
            assert_eq!(m.position(-1.0), X1);
            assert_eq!(m.position(T + 1.0), X0);
            assert_eq!(m.position(f32::NAN), X0);
            assert!(m.is_finished(T) && !m.is_finished(0.0));
            let mut last = m.position(0.0);
            for i in 1..=100 {
                let p = m.position(T * i as f32 / 100.0);
                assert!(p <= last + 1e-6, "{kind:?} monotonic");
                last = p;
            }
        }
    }

    #[test]
    fn degenerate_inputs_hold() {
        for t in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let m = Move::new(ProfileKind::Cubic, X0, X1, t);
            assert_eq!(m.position(0.0), X1);
        }
        assert_eq!(
            Move::new(ProfileKind::Linear, f32::NAN, X1, T).position(0.0),
            X1
        );
        assert_eq!(
            Move::new(ProfileKind::Linear, X0, f32::NAN, T).position(T),
            X0
        );
        assert_eq!(
            Move::new(ProfileKind::Linear, f32::NAN, f32::NAN, T).position(0.0),
            0.0
        );
        // Coefficients that overflow f32 (tiny T) fall back to a hold at the target.
        let m = Move::new(ProfileKind::Cubic, -3e38, 3e38, 1e-30);
        assert!(m.position(0.0).is_finite());
        assert_eq!(ProfileKind::from_u8(3), None);
    }
}
