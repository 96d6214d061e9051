//! Fifth-order polynomials: the recomputed swing path (thesis eq. 6.29–6.37) and the
//! minimum-jerk lift profile (eq. 6.40–6.43).

/// `x(t) = c0 + c1 t + c2 t² + c3 t³ + c4 t⁴ + c5 t⁵`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Quintic {
    c: [f64; 6],
}

impl Quintic {
    /// The quintic from position `x0`, velocity `v0` and acceleration `a0` at t = 0 to
    /// position `xf`, velocity `vf` and acceleration `af` at t = `tau` (`tau > 0`).
    ///
    /// With `af = 0` this is the thesis's eq. 6.29–6.34: `c0 = p_r`, `c1 = v_c`,
    /// `c2 = a_c/2`, and c5, c4, c3 as in 6.32–6.34 (written here through the residuals
    /// Δx, Δv, Δa that c3..c5 have to make up).
    pub(crate) fn boundary(x0: f64, v0: f64, a0: f64, xf: f64, vf: f64, af: f64, tau: f64) -> Self {
        let (c0, c1, c2) = (x0, v0, 0.5 * a0);
        let t2 = tau * tau;
        let dx = xf - c0 - c1 * tau - c2 * t2;
        let dv = vf - c1 - 2.0 * c2 * tau;
        let da = af - 2.0 * c2;
        let c3 = (10.0 * dx - 4.0 * dv * tau + 0.5 * da * t2) / (t2 * tau);
        let c4 = (-15.0 * dx + 7.0 * dv * tau - da * t2) / (t2 * t2);
        let c5 = (6.0 * dx - 3.0 * dv * tau + 0.5 * da * t2) / (t2 * t2 * tau);
        Quintic {
            c: [c0, c1, c2, c3, c4, c5],
        }
    }

    /// Position, velocity and acceleration at `t` (eq. 6.35–6.37).
    pub(crate) fn eval(&self, t: f64) -> (f64, f64, f64) {
        let c = &self.c;
        let x = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        let v = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
        let a = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        (x, v, a)
    }
}

/// Minimum-jerk rise from 0 to 1 over s in [0, 1]: `10s³ − 15s⁴ + 6s⁵` (eq. 6.40–6.43 with
/// `z_d = 1`, `s = t/T_e`; the thesis's 6.41–6.42 print c1, c2 where c4, c5 are meant:
/// c5 = 6/T_e⁵, c4 = −5/2·c5·T_e = −15/T_e⁴, c3 = −2·c4·T_e − 10/3·c5·T_e² = 10/T_e³).
/// Zero velocity and acceleration at both ends. Clamped outside [0, 1].
pub(crate) fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn meets_both_boundaries(
            x0 in -0.1..0.1f64, v0 in -0.5..0.5f64, a0 in -5.0..5.0f64,
            xf in -0.1..0.1f64, vf in -0.5..0.5f64, af in -5.0..5.0f64,
            tau in 0.01..1.0f64,
        ) {
            let q = Quintic::boundary(x0, v0, a0, xf, vf, af, tau);
            let (x, v, a) = q.eval(0.0);
            prop_assert!((x - x0).abs() < 1e-12 && (v - v0).abs() < 1e-12 && (a - a0).abs() < 1e-12);
            let (x, v, a) = q.eval(tau);
            prop_assert!((x - xf).abs() < 1e-9 * (1.0 + xf.abs()));
            prop_assert!((v - vf).abs() < 1e-8);
            prop_assert!((a - af).abs() < 1e-6);
        }
    }

    #[test]
    fn matches_thesis_c5() {
        // Eq. 6.32 with the landing acceleration zero.
        let (x0, v0, a0, xd, v, tl) = (0.02, -0.1, 0.3, -0.025, 0.1, 0.4);
        let q = Quintic::boundary(x0, v0, a0, xd, v, 0.0, tl);
        let c2 = a0 / 2.0;
        let c5 = (6.0 * (xd - x0 - tl * (v0 + v) / 2.0) - c2 * tl * tl) / tl.powi(5);
        assert_relative_eq!(q.c[5], c5, max_relative = 1e-12);
    }

    #[test]
    fn min_jerk_profile() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert_relative_eq!(min_jerk(1.0), 1.0);
        assert_relative_eq!(min_jerk(0.5), 0.5);
        assert_eq!(min_jerk(-1.0), 0.0);
        assert_relative_eq!(min_jerk(2.0), 1.0);
        // Zero slope at the ends.
        assert!(min_jerk(1e-3) < 1e-8);
        assert!(1.0 - min_jerk(1.0 - 1e-3) < 1e-8);
    }
}
