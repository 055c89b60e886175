//! Savitzky-Golay smoothing and differentiation with scipy's conventions, and the two numpy
//! helpers nuPlan applies around it (`np.round(x, 8)` and its heading `phase_unwrap`).

use crate::geometry::TAU;

/// Savitzky-Golay filter or derivative, as `scipy.signal.savgol_filter(x, window, polyorder,
/// deriv, delta, mode="interp")` computes it.
///
/// Away from the ends each output is a fixed linear combination of `window` samples: the
/// `deriv`-th derivative (divided by `delta^deriv`) of the least-squares polynomial of degree
/// `polyorder` through them. For an odd window that polynomial is evaluated at the middle
/// sample; for an even window scipy evaluates it half a sample after output index `i` (its
/// window covers `i - window/2 + 1 ..= i + window/2`), and so does this function. The first
/// and last `window / 2` outputs come from one polynomial fitted to the first (last) `window`
/// samples, as scipy's `interp` mode does.
///
/// Where scipy would raise, this function adapts instead: `window` is clamped to
/// `1..=x.len()`, `polyorder` to `window - 1`; a derivative above the polynomial degree is 0
/// everywhere (as in scipy). An empty input gives an empty output.
pub fn savgol(x: &[f64], window: usize, polyorder: usize, deriv: usize, delta: f64) -> Vec<f64> {
    let n = x.len();
    if n == 0 {
        return Vec::new();
    }
    let w = window.clamp(1, n);
    let p = polyorder.min(w - 1);
    if deriv > p {
        return vec![0.0; n];
    }
    let scale = delta.powi(deriv as i32).recip();
    let half = w / 2;
    // The interior window of output i starts at i - shift.
    let shift = (w - 1) / 2;
    let middle = (w as f64 - 1.0) / 2.0;
    let interior = fit_weights(w, p, deriv, middle);
    let mut y = vec![0.0; n];
    for (i, out) in y.iter_mut().enumerate().take(n - half).skip(half) {
        let start = i - shift;
        *out = dot(&interior, &x[start..start + w]) * scale;
    }
    for (i, out) in y.iter_mut().enumerate().take(half) {
        *out = dot(&fit_weights(w, p, deriv, i as f64), &x[..w]) * scale;
    }
    let tail = n - w;
    for (i, out) in y.iter_mut().enumerate().skip(n - half) {
        *out = dot(&fit_weights(w, p, deriv, (i - tail) as f64), &x[tail..]) * scale;
    }
    y
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(u, v)| u * v).sum()
}

/// Weights `w_j` such that `sum_j w_j x_j` is the `deriv`-th derivative (per sample) at
/// position `pos` of the least-squares polynomial of degree `polyorder` through the points
/// `(j, x_j)`, `j = 0..window`. The fit is done in coordinates centred and scaled to [-1, 1],
/// which keeps the normal equations well conditioned.
fn fit_weights(window: usize, polyorder: usize, deriv: usize, pos: f64) -> Vec<f64> {
    let m = polyorder + 1;
    let middle = (window as f64 - 1.0) / 2.0;
    let spread = if middle > 0.0 { middle } else { 1.0 };
    let u: Vec<f64> = (0..window).map(|j| (j as f64 - middle) / spread).collect();
    let powers: Vec<Vec<f64>> = u
        .iter()
        .map(|&uj| (0..m).map(|q| uj.powi(q as i32)).collect())
        .collect();
    let mut gram = vec![vec![0.0; m]; m];
    for row in &powers {
        for a in 0..m {
            for b in 0..m {
                gram[a][b] += row[a] * row[b];
            }
        }
    }
    // d^deriv/dt^deriv of u^q at pos, with du/dt = 1 / spread.
    let u0 = (pos - middle) / spread;
    let rhs: Vec<f64> = (0..m)
        .map(|q| {
            if q < deriv {
                0.0
            } else {
                let falling: f64 = ((q - deriv + 1)..=q).map(|f| f as f64).product();
                falling * u0.powi((q - deriv) as i32) / spread.powi(deriv as i32)
            }
        })
        .collect();
    let z = solve(gram, rhs);
    powers.iter().map(|row| dot(row, &z)).collect()
}

/// Solves the small dense system `a z = b` by Gaussian elimination with partial pivoting.
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let m = b.len();
    for col in 0..m {
        let pivot = (col..m)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, pivot);
        b.swap(col, pivot);
        let d = a[col][col];
        if d == 0.0 {
            continue;
        }
        let (top, bottom) = a.split_at_mut(col + 1);
        let pivot_row = &top[col];
        let pivot_rhs = b[col];
        for (row, rhs) in bottom.iter_mut().zip(b.iter_mut().skip(col + 1)) {
            let f = row[col] / d;
            if f != 0.0 {
                for (v, p) in row.iter_mut().zip(pivot_row).skip(col) {
                    *v -= f * p;
                }
                *rhs -= f * pivot_rhs;
            }
        }
    }
    let mut z = vec![0.0; m];
    for row in (0..m).rev() {
        let tail: f64 = (row + 1..m).map(|k| a[row][k] * z[k]).sum();
        let d = a[row][row];
        z[row] = if d == 0.0 { 0.0 } else { (b[row] - tail) / d };
    }
    z
}

/// `np.round(x, 8)`: scale by 1e8, round half to even, scale back.
pub(super) fn round8(x: f64) -> f64 {
    (x * 1e8).round_ties_even() / 1e8
}

/// nuPlan's `phase_unwrap`: subtracts `2 pi * cumsum(round(diff / 2 pi))` (numpy's round,
/// half to even) so that successive headings differ by at most pi.
pub(super) fn phase_unwrap(headings: &[f64]) -> Vec<f64> {
    let mut adjustment = 0.0;
    let mut out = Vec::with_capacity(headings.len());
    for (i, &h) in headings.iter().enumerate() {
        if i > 0 {
            adjustment += ((h - headings[i - 1]) / TAU).round_ties_even();
        }
        out.push(h - TAU * adjustment);
    }
    out
}
