//! The analytic truth of the chord tests: the length of a detector ray's
//! line inside an axis-aligned square, in f64. Shared by the Vulkan tests
//! (`it`) and the GPU-free ones (`model`) through `#[path]`.

/// Length of the line `u e_u + t e_d` (all t) inside the square
/// `[lo, hi]^2` of the xy-plane, in f64 (Liang-Barsky).
pub fn line_in_square(theta: f64, u: f64, lo: [f64; 2], hi: [f64; 2]) -> f64 {
    let (s, c) = theta.sin_cos();
    let p = [u * c, u * s];
    let d = [-s, c];
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for axis in 0..2 {
        if d[axis].abs() < 1e-12 {
            if p[axis] < lo[axis] || p[axis] > hi[axis] {
                return 0.0;
            }
            continue;
        }
        let a = (lo[axis] - p[axis]) / d[axis];
        let b = (hi[axis] - p[axis]) / d[axis];
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t1 - t0).max(0.0)
}
