//! Interpolating cubic spline with not-a-knot end conditions (thesis 2.4.4, eq. 2.13–2.18;
//! the same spline as MATLAB `csapi` and SciPy `CubicSpline(bc_type="not-a-knot")`).
//!
//! For knots `x_1 < … < x_n` with values `c_j`, piece `j` (0-based here, 1-based in the thesis)
//! is
//!
//! ```text
//! s_j(y) = k3_j y³ + k2_j y² + k1_j y + c_j,   y = p - x_j                      (2.13)
//! j: x_j <= p < x_{j+1};  p < x_1 uses the first piece, p >= x_{n-1} the last  (2.14–2.16)
//! s_j(0) = c_j,  s_j(x_{j+1} - x_j) = c_{j+1},  s' and s'' continuous          (2.17, 2.18)
//! not-a-knot: s''' continuous at x_2 and x_{n-1} (first two and last two pieces are one cubic)
//! ```
//!
//! The coefficients come from the second derivatives `M_j` at the knots, which solve an
//! `n × n` linear system: the interior rows are the usual
//! `h_{j-1} M_{j-1} + 2(h_{j-1}+h_j) M_j + h_j M_{j+1} = 6(d_j - d_{j-1})` (with
//! `h_j = x_{j+1}-x_j`, `d_j = (c_{j+1}-c_j)/h_j`), the first and last rows the not-a-knot
//! conditions `h_1 M_0 - (h_0+h_1) M_1 + h_0 M_2 = 0` (and mirrored). It is solved once, on
//! the device, by Gaussian elimination with partial pivoting in fixed arrays (no
//! allocation); `n` is a const generic (the thesis uses 7). All arithmetic is `f64`, so the
//! coefficients agree with a double-precision reference to about 1e-12.

use core::fmt;

/// Error of building a spline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum SplineError {
    /// Not-a-knot needs at least four points.
    TooFewPoints(usize),
    /// A knot or value is NaN or infinite (index of the point).
    NotFinite(usize),
    /// The knots are not strictly increasing (index of the first offending point).
    NotIncreasing(usize),
    /// The linear system is singular (knots too close together to resolve).
    Singular,
}

impl fmt::Display for SplineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooFewPoints(n) => write!(f, "not-a-knot spline needs >= 4 points, got {n}"),
            Self::NotFinite(i) => write!(f, "point {i} is not finite"),
            Self::NotIncreasing(i) => write!(f, "knot {i} is not greater than the previous one"),
            Self::Singular => f.write_str("spline system is singular"),
        }
    }
}

impl core::error::Error for SplineError {}

/// A not-a-knot cubic spline through `N` points (`N >= 4`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CubicSpline<const N: usize> {
    x: [f64; N],
    c: [f64; N],
    /// `[k1, k2, k3]` of piece `j` for `j < N - 1`; the last row is unused (zeros).
    k: [[f64; 3]; N],
}

impl<const N: usize> CubicSpline<N> {
    /// Builds the spline through `(x[j], c[j])`.
    ///
    /// # Errors
    /// [`SplineError::TooFewPoints`] for `N < 4`, [`SplineError::NotFinite`],
    /// [`SplineError::NotIncreasing`], [`SplineError::Singular`].
    pub fn new(x: [f64; N], c: [f64; N]) -> Result<Self, SplineError> {
        if N < 4 {
            return Err(SplineError::TooFewPoints(N));
        }
        for j in 0..N {
            if !(x[j].is_finite() && c[j].is_finite()) {
                return Err(SplineError::NotFinite(j));
            }
            if j > 0 && x[j] <= x[j - 1] {
                return Err(SplineError::NotIncreasing(j));
            }
        }
        let mut h = [0.0; N];
        let mut d = [0.0; N];
        for j in 0..N - 1 {
            h[j] = x[j + 1] - x[j];
            d[j] = (c[j + 1] - c[j]) / h[j];
        }
        // System A M = r in fixed arrays.
        let mut a = [[0.0f64; N]; N];
        let mut r = [0.0f64; N];
        a[0][0] = h[1];
        a[0][1] = -(h[0] + h[1]);
        a[0][2] = h[0];
        for i in 1..N - 1 {
            a[i][i - 1] = h[i - 1];
            a[i][i] = 2.0 * (h[i - 1] + h[i]);
            a[i][i + 1] = h[i];
            r[i] = 6.0 * (d[i] - d[i - 1]);
        }
        a[N - 1][N - 3] = h[N - 2];
        a[N - 1][N - 2] = -(h[N - 3] + h[N - 2]);
        a[N - 1][N - 1] = h[N - 3];
        let m = solve(a, r).ok_or(SplineError::Singular)?;
        let mut k = [[0.0; 3]; N];
        for j in 0..N - 1 {
            let k1 = d[j] - h[j] * (2.0 * m[j] + m[j + 1]) / 6.0;
            let k2 = m[j] / 2.0;
            let k3 = (m[j + 1] - m[j]) / (6.0 * h[j]);
            if !(k1.is_finite() && k2.is_finite() && k3.is_finite()) {
                return Err(SplineError::Singular);
            }
            k[j] = [k1, k2, k3];
        }
        Ok(Self { x, c, k })
    }

    /// The spline of collinear points (pieces with `k1 = d_j`, `k2 = k3 = 0`), which is what
    /// [`CubicSpline::new`] computes for them, without the solve. The caller guarantees
    /// strictly increasing, finite knots.
    pub(crate) fn linear(x: [f64; N], c: [f64; N]) -> Self {
        let mut k = [[0.0; 3]; N];
        for j in 0..N.saturating_sub(1) {
            k[j][0] = (c[j + 1] - c[j]) / (x[j + 1] - x[j]);
        }
        Self { x, c, k }
    }

    /// The knots.
    pub const fn knots(&self) -> &[f64; N] {
        &self.x
    }

    /// The values at the knots.
    pub const fn values(&self) -> &[f64; N] {
        &self.c
    }

    /// Coefficients `[k1, k2, k3]` of piece `j` (0-based, `j < N - 1`), `None` otherwise.
    pub fn coefficients(&self, j: usize) -> Option<[f64; 3]> {
        if j + 1 < N {
            self.k.get(j).copied()
        } else {
            None
        }
    }

    /// Index of the piece used at `p` (eq. 2.14–2.16): the last `j` with `x_j <= p`, the
    /// first piece below `x_1`, the last piece from `x_{n-1}` on (also for NaN: the first).
    pub fn piece(&self, p: f64) -> usize {
        let mut j = 0;
        for i in 1..N - 1 {
            if self.x[i] <= p {
                j = i;
            } else {
                break;
            }
        }
        j
    }

    /// Value at `p`, extrapolating with the end pieces outside the knots. NaN gives NaN.
    pub fn eval(&self, p: f64) -> f64 {
        let j = self.piece(p);
        let [k1, k2, k3] = self.k[j];
        let y = p - self.x[j];
        self.c[j] + y * (k1 + y * (k2 + y * k3))
    }

    /// First derivative at `p` (same pieces as [`CubicSpline::eval`]).
    pub fn derivative(&self, p: f64) -> f64 {
        let j = self.piece(p);
        let [k1, k2, k3] = self.k[j];
        let y = p - self.x[j];
        k1 + y * (2.0 * k2 + 3.0 * y * k3)
    }
}

/// Gaussian elimination with partial pivoting; `None` if a pivot vanishes.
fn solve<const N: usize>(mut a: [[f64; N]; N], mut r: [f64; N]) -> Option<[f64; N]> {
    let scale = a
        .iter()
        .flatten()
        .fold(0.0f64, |m, v| m.max(libm::fabs(*v)));
    let tiny = scale * 1e-14;
    for col in 0..N {
        let mut piv = col;
        for row in col + 1..N {
            if libm::fabs(a[row][col]) > libm::fabs(a[piv][col]) {
                piv = row;
            }
        }
        let pivot = libm::fabs(a[piv][col]);
        if pivot.is_nan() || pivot <= tiny {
            return None;
        }
        a.swap(col, piv);
        r.swap(col, piv);
        let (upper, lower) = a.split_at_mut(col + 1);
        let pivot_row = &upper[col];
        let (r_upper, r_lower) = r.split_at_mut(col + 1);
        let r_pivot = r_upper[col];
        for (row, r_row) in lower.iter_mut().zip(r_lower.iter_mut()) {
            let f = row[col] / pivot_row[col];
            if f != 0.0 {
                for (v, p) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                    *v -= f * p;
                }
                *r_row -= f * r_pivot;
            }
        }
    }
    let mut m = [0.0; N];
    for row in (0..N).rev() {
        let mut acc = r[row];
        for k in row + 1..N {
            acc -= a[row][k] * m[k];
        }
        m[row] = acc / a[row][row];
    }
    m.iter().all(|v| v.is_finite()).then_some(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    const X: [f64; 7] = [0.80, 1.55, 2.31, 3.12, 3.90, 4.72, 5.49];
    const C: [f64; 7] = [312.0, 905.5, 1530.25, 2190.0, 2801.75, 3390.0, 3905.5];

    /// Reference computed once with SciPy 1.17.1:
    /// `CubicSpline(X, C, bc_type='not-a-knot')`, printing `s(p)` and `s(p, 1)` with
    /// `repr(float(..))`. Points below 0.80 and above 5.49 exercise the end-piece
    /// extrapolation (eq. 2.15, 2.16), which SciPy also does with the end polynomials.
    const SCIPY: [(f64, f64, f64); 14] = [
        (0.0, -259.28270318001336, 658.4123136249148),
        (0.5, 88.28439807123448, 728.6644696571312),
        (0.8, 312.0, 761.6238927143783),
        (1.0, 466.19014475417237, 779.7668953516751),
        (1.55, 905.5, 813.8616250756611),
        (2.0, 1274.718113739773, 824.5225557277436),
        (2.7, 1849.7233631646175, 815.1720558844703),
        (3.12, 2190.0, 804.8339532871728),
        (3.5, 2492.978174781539, 787.4289296870805),
        (4.4, 3166.828786135237, 708.7493057322972),
        (5.0, 3580.229063852688, 672.4922074339592),
        (5.49, 3905.5, 657.3055584274921),
        (5.8, 4108.6794860859145, 654.3948924894048),
        (6.2, 4370.93212932334, 658.3085847827975),
    ];

    /// SciPy's `s.c[:, j]` = (k3, k2, k1, c_j) for the first and last pieces.
    const SCIPY_PIECE_0: [f64; 3] = [761.6238927143783, 49.18745266077652, -12.766486891781824];
    const SCIPY_PIECE_5: [f64; 3] = [686.992548016925, -29.674150675045077, 9.00163178171505];

    #[test]
    fn matches_scipy_not_a_knot() {
        let s = CubicSpline::new(X, C).unwrap();
        for (p, v, dv) in SCIPY {
            assert!(
                (s.eval(p) - v).abs() < 1e-9,
                "s({p}) = {} want {v}",
                s.eval(p)
            );
            assert!(
                (s.derivative(p) - dv).abs() < 1e-9,
                "s'({p}) = {} want {dv}",
                s.derivative(p)
            );
        }
        for (got, want) in s.coefficients(0).unwrap().iter().zip(SCIPY_PIECE_0) {
            assert!((got - want).abs() < 1e-9);
        }
        for (got, want) in s.coefficients(5).unwrap().iter().zip(SCIPY_PIECE_5) {
            assert!((got - want).abs() < 1e-9);
        }
        assert!(s.coefficients(6).is_none());
    }

    #[test]
    fn not_a_knot_third_derivative_continuous() {
        let s = CubicSpline::new(X, C).unwrap();
        let k3 = |j: usize| s.coefficients(j).unwrap()[2];
        assert!((k3(0) - k3(1)).abs() < 1e-9);
        assert!((k3(4) - k3(5)).abs() < 1e-9);
        assert!((k3(1) - k3(2)).abs() > 1.0, "interior knots are real knots");
    }

    #[test]
    fn piece_selection_eq_2_14_to_2_16() {
        let s = CubicSpline::new(X, C).unwrap();
        assert_eq!(s.piece(-1.0), 0);
        assert_eq!(s.piece(0.8), 0);
        assert_eq!(s.piece(1.55), 1);
        assert_eq!(s.piece(1.549), 0);
        assert_eq!(s.piece(4.72), 5);
        assert_eq!(s.piece(5.49), 5);
        assert_eq!(s.piece(100.0), 5);
        assert_eq!(s.piece(f64::NAN), 0);
        assert!(s.eval(f64::NAN).is_nan());
    }

    #[test]
    fn interpolates_and_reproduces_cubics() {
        let s = CubicSpline::new(X, C).unwrap();
        for (x, c) in X.iter().zip(C) {
            assert!((s.eval(*x) - c).abs() < 1e-9);
        }
        // Not-a-knot reproduces any cubic exactly, also when extrapolating.
        let f = |x: f64| 2.0 - 3.0 * x + 0.5 * x * x - 0.25 * x * x * x;
        let s = CubicSpline::new(X, X.map(f)).unwrap();
        for p in [-1.0, 0.3, 2.9, 4.0, 7.5] {
            assert!((s.eval(p) - f(p)).abs() < 1e-9);
        }
    }

    #[test]
    fn rejects_bad_points() {
        let mut x = X;
        x[3] = x[2];
        assert_eq!(CubicSpline::new(x, C), Err(SplineError::NotIncreasing(3)));
        let mut c = C;
        c[6] = f64::INFINITY;
        assert_eq!(CubicSpline::new(X, c), Err(SplineError::NotFinite(6)));
        let mut x = X;
        x[0] = f64::NAN;
        assert_eq!(CubicSpline::new(x, C), Err(SplineError::NotFinite(0)));
        assert_eq!(
            CubicSpline::new([0.0, 1.0, 2.0], [0.0; 3]),
            Err(SplineError::TooFewPoints(3))
        );
        // Knots so close that the system cannot be resolved.
        let x = [0.0, 1e-300, 2e-300, 3e-300, 4e-300, 5e-300, 1.0];
        assert!(CubicSpline::new(x, C).is_err());
    }
}
