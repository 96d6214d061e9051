//! Potentiometer calibration (thesis 2.4.4): seven measured points (true angle in rad, ADC
//! value) and the not-a-knot spline through them.
//!
//! * Forward, [`Calibration::angle_to_adc`]: the wanted angle to the ADC value that the
//!   controller must reach — the thesis's use of the spline, evaluated every control cycle.
//! * Inverse, [`Calibration::adc_to_angle`]: the measured ADC value to the true angle, for
//!   the present-position register (3) and to start the set point where the servo stands
//!   when the motor is switched on. It is the exact inverse of the same spline, found by a
//!   safeguarded Newton iteration (Newton steps kept inside a bisection bracket, at most 60
//!   iterations, converging to 1e-12 rad). A second spline through the swapped points would
//!   not be the inverse of the first, so a servo at rest on its target would report a
//!   position different from the target; the inverse does not have that error.
//!
//! Both directions work on one **domain** `[lo, hi]`: the knot range `[x_1, x_7]`, extended by
//! the end pieces (eq. 2.15, 2.16) as far as they stay monotonic, and never beyond
//! `[0, 2π]` (the register range, unless the knots themselves lie beyond it). Angles outside
//! the domain are clamped to it, so an extrapolating end piece that would turn back can never
//! drive the servo the wrong way. The spline must be strictly monotonic over the knots
//! (increasing or decreasing); [`Calibration::new`] rejects a calibration that is not.

use core::f64::consts::{PI, TAU};
use core::fmt;

use crate::spline::{CubicSpline, SplineError};

/// Number of calibration points (thesis: seven).
pub const CALIBRATION_POINTS: usize = 7;

/// The reference angles of the stored calibration, degrees: 45°, 90°, …, 315° (the usable
/// range in equal steps). The extension registers 15..=21 hold the ADC value at each.
pub const REFERENCE_DEG: [f64; CALIBRATION_POINTS] =
    [45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0];

/// One measured calibration point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationPoint {
    /// True angle, rad (same scale as the position registers: 0..2π, 180° at the centre).
    pub angle_rad: f64,
    /// ADC reading at that angle, counts.
    pub adc: f64,
}

/// Error of building a calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CalibrationError {
    /// The spline cannot be built from the points.
    Spline(SplineError),
    /// The spline is not strictly monotonic over this piece (0-based), so an ADC value would
    /// not name one angle.
    NotMonotonic(usize),
}

impl fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Spline(e) => write!(f, "calibration spline: {e}"),
            Self::NotMonotonic(j) => write!(f, "calibration spline not monotonic on piece {j}"),
        }
    }
}

impl core::error::Error for CalibrationError {}

impl From<SplineError> for CalibrationError {
    fn from(e: SplineError) -> Self {
        Self::Spline(e)
    }
}

/// A validated calibration: the spline and its monotonic domain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    spline: CubicSpline<CALIBRATION_POINTS>,
    lo: f64,
    hi: f64,
    /// +1 if the ADC value rises with the angle, -1 if it falls.
    sign: f64,
}

/// Real roots of `a y² + b y + c = 0` (up to two; NaN marks a missing root).
fn quadratic_roots(a: f64, b: f64, c: f64) -> [f64; 2] {
    if a == 0.0 {
        return if b == 0.0 {
            [f64::NAN; 2]
        } else {
            [-c / b, f64::NAN]
        };
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return [f64::NAN; 2];
    }
    let q = -0.5 * (b + libm::copysign(libm::sqrt(disc), b));
    if q == 0.0 {
        return [0.0, f64::NAN];
    }
    [q / a, c / q]
}

impl Calibration {
    /// Builds the calibration from seven points, in any order of angle.
    ///
    /// # Errors
    /// [`CalibrationError::Spline`] (non-finite values, repeated angles),
    /// [`CalibrationError::NotMonotonic`].
    pub fn new(points: [CalibrationPoint; CALIBRATION_POINTS]) -> Result<Self, CalibrationError> {
        let mut pts = points;
        // Insertion sort by angle (NaN angles are caught by the spline as not finite).
        for i in 1..pts.len() {
            let mut j = i;
            while j > 0 && pts[j - 1].angle_rad > pts[j].angle_rad {
                pts.swap(j - 1, j);
                j -= 1;
            }
        }
        let x = pts.map(|p| p.angle_rad);
        let c = pts.map(|p| p.adc);
        let spline = CubicSpline::new(x, c)?;
        let n = CALIBRATION_POINTS;
        let sign = if c[n - 1] > c[0] { 1.0 } else { -1.0 };
        // Strict monotonicity over every piece: sign * s'(y) > 0 on [0, h].
        for j in 0..n - 1 {
            let [k1, k2, k3] = spline.coefficients(j).unwrap_or([0.0; 3]);
            let h = x[j + 1] - x[j];
            let ds = |y: f64| sign * (k1 + y * (2.0 * k2 + 3.0 * y * k3));
            let mut min = ds(0.0).min(ds(h));
            if k3 != 0.0 {
                let y_star = -k2 / (3.0 * k3);
                if y_star > 0.0 && y_star < h {
                    min = min.min(ds(y_star));
                }
            }
            if min.is_nan() || min <= 0.0 {
                return Err(CalibrationError::NotMonotonic(j));
            }
        }
        // Extend by the end pieces while they stay monotonic, within [0, 2π].
        let [k1, k2, k3] = spline.coefficients(0).unwrap_or([0.0; 3]);
        let below = quadratic_roots(3.0 * k3, 2.0 * k2, k1)
            .into_iter()
            .filter(|y| *y < 0.0)
            .fold(f64::NEG_INFINITY, f64::max);
        let lo = (x[0] + below).max(x[0].min(0.0));
        let last = n - 2;
        let [k1, k2, k3] = spline.coefficients(last).unwrap_or([0.0; 3]);
        let h_last = x[n - 1] - x[last];
        let above = quadratic_roots(3.0 * k3, 2.0 * k2, k1)
            .into_iter()
            .filter(|y| *y > h_last)
            .fold(f64::INFINITY, f64::min);
        let hi = (x[last] + above).min(x[n - 1].max(TAU));
        Ok(Self {
            spline,
            lo,
            hi,
            sign,
        })
    }

    /// An ideal linear potentiometer for the 12-bit ADC: 0 counts at 30°, 4095 counts at
    /// 330° (300° of electrical travel centred on 180°), seven points evenly spaced over
    /// 45°..315°. Useful as a default and in tests; a real servo is measured.
    pub fn nominal() -> Self {
        let counts_per_rad = 4095.0 / (300.0 * PI / 180.0);
        let mut points = [CalibrationPoint {
            angle_rad: 0.0,
            adc: 0.0,
        }; CALIBRATION_POINTS];
        for (j, p) in points.iter_mut().enumerate() {
            let deg = 45.0 + 45.0 * j as f64;
            p.angle_rad = deg * PI / 180.0;
            p.adc = (p.angle_rad - 30.0 * PI / 180.0) * counts_per_rad;
        }
        let x = points.map(|p| p.angle_rad);
        let c = points.map(|p| p.adc);
        // Collinear points: the not-a-knot spline is the line itself, whose derivative never
        // vanishes, so the domain is the whole register range.
        Self {
            spline: CubicSpline::linear(x, c),
            lo: 0.0,
            hi: TAU,
            sign: 1.0,
        }
    }

    /// The calibration through the ADC values at the [`REFERENCE_DEG`] angles (the form the
    /// firmware stores, registers 15..=21).
    ///
    /// # Errors
    /// As [`Calibration::new`].
    pub fn from_reference_adc(adc: [f64; CALIBRATION_POINTS]) -> Result<Self, CalibrationError> {
        let mut points = [CalibrationPoint {
            angle_rad: 0.0,
            adc: 0.0,
        }; CALIBRATION_POINTS];
        for (j, p) in points.iter_mut().enumerate() {
            p.angle_rad = REFERENCE_DEG[j] * PI / 180.0;
            p.adc = adc[j];
        }
        Self::new(points)
    }

    /// The ADC values of this calibration at the [`REFERENCE_DEG`] angles.
    pub fn reference_adc(&self) -> [f64; CALIBRATION_POINTS] {
        REFERENCE_DEG.map(|d| self.angle_to_adc(d * PI / 180.0))
    }

    /// The spline through the calibration points.
    pub const fn spline(&self) -> &CubicSpline<CALIBRATION_POINTS> {
        &self.spline
    }

    /// The monotonic domain `(lo, hi)` in rad, see the module docs.
    pub const fn domain(&self) -> (f64, f64) {
        (self.lo, self.hi)
    }

    /// Whether the ADC value rises with the angle.
    pub fn is_increasing(&self) -> bool {
        self.sign > 0.0
    }

    /// ADC value (counts) at which the servo stands at `angle_rad`; the angle is clamped to
    /// the domain (NaN counts as the domain's lower end).
    pub fn angle_to_adc(&self, angle_rad: f64) -> f64 {
        let p = if angle_rad.is_nan() {
            self.lo
        } else {
            angle_rad.clamp(self.lo, self.hi)
        };
        self.spline.eval(p)
    }

    /// True angle (rad) at which the ADC reads `adc`; readings beyond the domain's ends map
    /// to the ends (NaN to the lower end).
    pub fn adc_to_angle(&self, adc: f64) -> f64 {
        let s = self.sign;
        let f = |p: f64| s * (self.spline.eval(p) - adc);
        let (mut a, mut b) = (self.lo, self.hi);
        let (fa, fb) = (f(a), f(b));
        if adc.is_nan() || fa.is_nan() || fa >= 0.0 {
            return a;
        }
        if fb.is_nan() || fb <= 0.0 {
            return b;
        }
        // Narrow the bracket to one piece using the knot values.
        let knots = self.spline.knots();
        for &xk in knots.iter().take(CALIBRATION_POINTS - 1).skip(1) {
            if xk > a && xk < b {
                if f(xk) < 0.0 {
                    a = xk;
                } else {
                    b = xk;
                }
            }
        }
        let (fa, fb) = (f(a), f(b));
        let mut p = if fb - fa > 0.0 {
            a - fa * (b - a) / (fb - fa)
        } else {
            0.5 * (a + b)
        };
        for _ in 0..60 {
            let fp = f(p);
            if fp == 0.0 {
                return p;
            }
            if fp < 0.0 {
                a = p;
            } else {
                b = p;
            }
            let slope = s * self.spline.derivative(p);
            let newton = p - fp / slope;
            let next = if slope > 0.0 && newton > a && newton < b {
                newton
            } else {
                0.5 * (a + b)
            };
            if libm::fabs(next - p) < 1e-12 || b - a < 1e-12 {
                return next;
            }
            p = next;
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(x: [f64; 7], c: [f64; 7]) -> [CalibrationPoint; 7] {
        core::array::from_fn(|j| CalibrationPoint {
            angle_rad: x[j],
            adc: c[j],
        })
    }

    /// A non-linear potentiometer: ADC = 2048 + 720 (x - π) + 25 sin(2x), sampled unevenly.
    fn measured() -> Calibration {
        let x = [0.75, 1.5, 2.4, 3.1, 3.95, 4.8, 5.55];
        let c = x.map(|x: f64| 2048.0 + 720.0 * (x - PI) + 25.0 * libm::sin(2.0 * x));
        Calibration::new(pts(x, c)).unwrap()
    }

    #[test]
    fn inverse_is_exact() {
        let cal = measured();
        let (lo, hi) = cal.domain();
        assert!(lo <= 0.75 && hi >= 5.55);
        let mut p = lo;
        while p <= hi {
            let adc = cal.angle_to_adc(p);
            let back = cal.adc_to_angle(adc);
            assert!((back - p).abs() < 1e-9, "p {p} adc {adc} back {back}");
            p += 0.01;
        }
    }

    #[test]
    fn clamps_outside_domain() {
        let cal = Calibration::nominal();
        assert_eq!(cal.domain(), (0.0, TAU));
        assert!((cal.adc_to_angle(-1e6) - 0.0).abs() < 1e-12);
        assert!((cal.adc_to_angle(1e6) - TAU).abs() < 1e-12);
        assert_eq!(cal.adc_to_angle(f64::NAN), 0.0);
        assert_eq!(cal.angle_to_adc(-3.0), cal.angle_to_adc(0.0));
        assert_eq!(cal.angle_to_adc(f64::NAN), cal.angle_to_adc(0.0));
        // Nominal: 0 counts at 30°, 4095 at 330°.
        assert!((cal.angle_to_adc(PI / 6.0)).abs() < 1e-9);
        assert!((cal.angle_to_adc(11.0 * PI / 6.0) - 4095.0).abs() < 1e-9);
    }

    #[test]
    fn decreasing_potentiometer() {
        let x = [0.8, 1.6, 2.4, 3.2, 4.0, 4.8, 5.6];
        let c = x.map(|x: f64| 4000.0 - 700.0 * x + 10.0 * libm::cos(x));
        let cal = Calibration::new(pts(x, c)).unwrap();
        assert!(!cal.is_increasing());
        for p in [0.9, 2.0, 3.3, 5.5] {
            assert!((cal.adc_to_angle(cal.angle_to_adc(p)) - p).abs() < 1e-9);
        }
    }

    #[test]
    fn unsorted_points_are_sorted() {
        let x = [0.75, 1.5, 2.4, 3.1, 3.95, 4.8, 5.55];
        let c = x.map(|x: f64| 100.0 + 700.0 * x);
        let mut p = pts(x, c);
        p.swap(0, 6);
        p.swap(2, 4);
        let cal = Calibration::new(p).unwrap();
        assert_eq!(cal.spline().knots(), &x);
    }

    #[test]
    fn end_piece_turning_back_limits_the_domain() {
        // Saturating at the top: the last piece's extrapolation turns back above 5.5 rad.
        let x = [0.8, 1.6, 2.4, 3.2, 4.0, 4.8, 5.5];
        let c = [300.0, 900.0, 1500.0, 2100.0, 2650.0, 3050.0, 3200.0];
        let cal = Calibration::new(pts(x, c)).unwrap();
        let (_, hi) = cal.domain();
        assert!(hi > 5.5 && hi < TAU, "hi {hi}");
        assert!(cal.spline().derivative(hi).abs() < 1e-6);
        // Beyond hi the set point stays at the top, it does not come back down.
        assert_eq!(cal.angle_to_adc(6.2), cal.angle_to_adc(hi));
        assert!((cal.adc_to_angle(5000.0) - hi).abs() < 1e-12);
    }

    #[test]
    fn rejects_non_monotonic_and_bad_points() {
        let x = [0.8, 1.6, 2.4, 3.2, 4.0, 4.8, 5.6];
        let c = [300.0, 900.0, 800.0, 2100.0, 2700.0, 3300.0, 3900.0];
        assert!(matches!(
            Calibration::new(pts(x, c)),
            Err(CalibrationError::NotMonotonic(_))
        ));
        let flat = [1000.0; 7];
        assert!(matches!(
            Calibration::new(pts(x, flat)),
            Err(CalibrationError::NotMonotonic(_))
        ));
        let mut bad = x;
        bad[2] = f64::NAN;
        assert!(matches!(
            Calibration::new(pts(bad, c)),
            Err(CalibrationError::Spline(_))
        ));
    }
}
