//! Region moments: raw and central moments of pixel sets and polygons (Green's theorem), Hu's
//! invariants, principal axes and the principal frame with its sign convention.

/// Normalised skewness |μ'₃₀| / μ'₂₀^1.5 along the principal axis below which the 180° choice is not
/// trustworthy: the blob is (nearly) symmetric about its minor axis.
pub const SKEW_AMBIGUOUS: f64 = 0.05;
/// Principal-axis ratio √(λ₂/λ₁) above which the axis itself is undefined (discs, squares).
pub const AXIS_ISOTROPIC: f64 = 0.98;

/// Raw moments M_ab for a + b ≤ 3 and central moments μ_ab.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moments {
    pub m00: f64,
    pub m10: f64,
    pub m01: f64,
    pub m20: f64,
    pub m11: f64,
    pub m02: f64,
    pub m30: f64,
    pub m21: f64,
    pub m12: f64,
    pub m03: f64,
    pub mu20: f64,
    pub mu11: f64,
    pub mu02: f64,
    pub mu30: f64,
    pub mu21: f64,
    pub mu12: f64,
    pub mu03: f64,
}

impl Moments {
    /// Moments of a pixel set.
    pub fn from_pixels(pixels: impl IntoIterator<Item = (f64, f64)>) -> Moments {
        let mut s = [0.0f64; 10];
        for (x, y) in pixels {
            let (x2, y2) = (x * x, y * y);
            s[0] += 1.0;
            s[1] += x;
            s[2] += y;
            s[3] += x2;
            s[4] += x * y;
            s[5] += y2;
            s[6] += x2 * x;
            s[7] += x2 * y;
            s[8] += x * y2;
            s[9] += y2 * y;
        }
        Self::from_raw(s)
    }

    /// From raw sums [m00, m10, m01, m20, m11, m02, m30, m21, m12, m03].
    pub fn from_raw(s: [f64; 10]) -> Moments {
        let [m00, m10, m01, m20, m11, m02, m30, m21, m12, m03] = s;
        let (xc, yc) = if m00 > 0.0 {
            (m10 / m00, m01 / m00)
        } else {
            (0.0, 0.0)
        };
        let mu20 = m20 - xc * m10;
        let mu11 = m11 - xc * m01;
        let mu02 = m02 - yc * m01;
        let mu30 = m30 - 3.0 * xc * m20 + 2.0 * xc * xc * m10;
        let mu21 = m21 - 2.0 * xc * m11 - yc * m20 + 2.0 * xc * xc * m01;
        let mu12 = m12 - 2.0 * yc * m11 - xc * m02 + 2.0 * yc * yc * m10;
        let mu03 = m03 - 3.0 * yc * m02 + 2.0 * yc * yc * m01;
        Moments {
            m00,
            m10,
            m01,
            m20,
            m11,
            m02,
            m30,
            m21,
            m12,
            m03,
            mu20,
            mu11,
            mu02,
            mu30,
            mu21,
            mu12,
            mu03,
        }
    }

    pub fn centroid(&self) -> (f64, f64) {
        (self.m10 / self.m00, self.m01 / self.m00)
    }

    /// Normalised central moments η_pq = μ_pq / μ₀₀^(1 + (p+q)/2): [η20, η11, η02, η30, η21, η12, η03].
    pub fn eta(&self) -> [f64; 7] {
        let a = self.m00;
        let n2 = a * a;
        let n3 = a.powf(2.5);
        [
            self.mu20 / n2,
            self.mu11 / n2,
            self.mu02 / n2,
            self.mu30 / n3,
            self.mu21 / n3,
            self.mu12 / n3,
            self.mu03 / n3,
        ]
    }

    /// Hu's seven invariants (φ₁ = the book's MI₁, Eq. 11.30).
    pub fn hu(&self) -> [f64; 7] {
        let [n20, n11, n02, n30, n21, n12, n03] = self.eta();
        let a = n30 + n12;
        let b = n21 + n03;
        [
            n20 + n02,
            (n20 - n02).powi(2) + 4.0 * n11 * n11,
            (n30 - 3.0 * n12).powi(2) + (3.0 * n21 - n03).powi(2),
            a * a + b * b,
            (n30 - 3.0 * n12) * a * (a * a - 3.0 * b * b) + (3.0 * n21 - n03) * b * (3.0 * a * a - b * b),
            (n20 - n02) * (a * a - b * b) + 4.0 * n11 * a * b,
            (3.0 * n21 - n03) * a * (a * a - 3.0 * b * b) - (n30 - 3.0 * n12) * b * (3.0 * a * a - b * b),
        ]
    }

    /// Principal axes: (θ of the major axis in (−π/2, π/2], λ₁ ≥ λ₂ eigenvalues of the covariance).
    pub fn principal(&self) -> (f64, f64, f64) {
        let (a, b, c) = (self.mu20 / self.m00, self.mu11 / self.m00, self.mu02 / self.m00);
        let theta = 0.5 * (2.0 * b).atan2(a - c);
        let d = ((a - c) * (a - c) + 4.0 * b * b).sqrt();
        (theta, 0.5 * (a + c + d), 0.5 * (a + c - d))
    }

    /// Third moment along the axis at angle θ (about the centroid): Σ (x')³.
    pub fn skew_along(&self, theta: f64) -> f64 {
        let (s, c) = theta.sin_cos();
        // x' = c·dx + s·dy; (x')³ expands with the central third moments.
        c * c * c * self.mu30
            + 3.0 * c * c * s * self.mu21
            + 3.0 * c * s * s * self.mu12
            + s * s * s * self.mu03
    }
}

/// Raw area moments of a simple polygon (Green's theorem), [m00, m10, m01, m20, m11, m02, m30, m21,
/// m12, m03]; negative for clockwise polygons, so holes given clockwise subtract.
pub fn polygon_moments(p: &[[f64; 2]]) -> [f64; 10] {
    let n = p.len();
    let mut m = [0.0f64; 10];
    for i in 0..n {
        let [x0, y0] = p[i];
        let [x1, y1] = p[(i + 1) % n];
        let a = x0 * y1 - x1 * y0;
        m[0] += a;
        m[1] += (x0 + x1) * a;
        m[2] += (y0 + y1) * a;
        m[3] += (x0 * x0 + x0 * x1 + x1 * x1) * a;
        m[4] += (x0 * y1 + 2.0 * x0 * y0 + 2.0 * x1 * y1 + x1 * y0) * a;
        m[5] += (y0 * y0 + y0 * y1 + y1 * y1) * a;
        m[6] += (x0 * x0 * x0 + x0 * x0 * x1 + x0 * x1 * x1 + x1 * x1 * x1) * a;
        m[7] += (x0 * x0 * (3.0 * y0 + y1) + 2.0 * x0 * x1 * (y0 + y1) + x1 * x1 * (y0 + 3.0 * y1)) * a;
        m[8] += (y0 * y0 * (3.0 * x0 + x1) + 2.0 * y0 * y1 * (x0 + x1) + y1 * y1 * (x0 + 3.0 * x1)) * a;
        m[9] += (y0 * y0 * y0 + y0 * y0 * y1 + y0 * y1 * y1 + y1 * y1 * y1) * a;
    }
    let d = [2.0, 6.0, 6.0, 12.0, 24.0, 12.0, 20.0, 60.0, 60.0, 20.0];
    for (v, k) in m.iter_mut().zip(d) {
        *v /= k;
    }
    m
}

/// Moments of a region: outer polygon minus holes (any orientation given).
pub fn region_moments(outer: &[[f64; 2]], holes: &[Vec<[f64; 2]>]) -> Moments {
    let mut m = polygon_moments(outer);
    if m[0] < 0.0 {
        m.iter_mut().for_each(|v| *v = -*v);
    }
    for h in holes {
        let mut hm = polygon_moments(h);
        if hm[0] < 0.0 {
            hm.iter_mut().for_each(|v| *v = -*v);
        }
        for (a, b) in m.iter_mut().zip(hm) {
            *a -= b;
        }
    }
    Moments::from_raw(m)
}

/// Principal frame of a region: (centroid, major-axis angle, axis_defined, sign_defined). The sign
/// of x points toward the heavier third-moment tail along the major axis; when the region is symmetric
/// about its minor axis, toward the side that makes the minor-axis tail along +y the heavier one.
pub fn principal_frame(m: &Moments) -> ([f64; 2], f64, bool, bool) {
    let (theta, l1, l2) = m.principal();
    let axis = l1 > 0.0 && (l2 / l1).sqrt() <= AXIS_ISOTROPIC;
    let skew = m.skew_along(theta);
    let norm = if l1 > 0.0 {
        skew.abs() / (m.m00 * l1.powf(1.5))
    } else {
        0.0
    };
    // Minor-axis skew: a part symmetric about its minor axis (a trapezoid) still has a direction.
    let skew_y = m.skew_along(theta + std::f64::consts::FRAC_PI_2);
    let norm_y = if l2 > 0.0 {
        skew_y.abs() / (m.m00 * l2.powf(1.5))
    } else {
        0.0
    };
    let (angle, sign) = if !axis {
        (theta, false)
    } else if norm >= SKEW_AMBIGUOUS {
        (
            if skew < 0.0 {
                theta + std::f64::consts::PI
            } else {
                theta
            },
            true,
        )
    } else if norm_y >= SKEW_AMBIGUOUS {
        // +y toward the heavier minor-axis tail fixes the sign of x.
        (
            if skew_y < 0.0 {
                theta + std::f64::consts::PI
            } else {
                theta
            },
            true,
        )
    } else {
        (theta, false)
    };
    let (cx, cy) = m.centroid();
    ([cx, cy], super::frames::wrap_pi(angle), axis, sign)
}
