//! Image operations with the textbook's exact semantics (Niku ch. 11), in plain Rust on small grids.
//! The fast paths used on camera images live in [`crate::vision::threshold`] and [`crate::vision::blobs`] (OpenCV);
//! these reproduce the book's worked examples and define what the fast paths must agree with.
//!
//! Grids are row-major, `grid[row][col]`, row 0 at the top (the book's row 1, column a).

/// A grey-level grid (f64 so masks with fractions and negative results are exact).
pub type Grid = Vec<Vec<f64>>;

/// What happens to the ⌊n/2⌋ border rows and columns a mask cannot cover.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Border {
    /// Set to 0 (the book's Ex. 11.5).
    Zero,
    /// Keep the input values.
    Keep,
}

/// The book's convolution (Eq. 11.4): correlation with an n×n mask (not flipped), divided by
/// S = Σ mask (S = 1 when the sum is 0), written into a new image; `round` rounds half away from zero.
pub fn convolve(img: &Grid, mask: &Grid, border: Border, round: bool) -> Grid {
    let n = mask.len();
    let h = n / 2;
    let s: f64 = mask.iter().flatten().sum();
    let s = if s == 0.0 { 1.0 } else { s };
    let rows = img.len();
    let cols = img.first().map_or(0, |r| r.len());
    let mut out = match border {
        Border::Zero => vec![vec![0.0; cols]; rows],
        Border::Keep => img.clone(),
    };
    if rows < n || cols < n {
        return out;
    }
    for r in h..rows - h {
        for c in h..cols - h {
            let mut acc = 0.0;
            for (i, mrow) in mask.iter().enumerate() {
                for (j, m) in mrow.iter().enumerate() {
                    acc += m * img[r + i - h][c + j - h];
                }
            }
            let v = acc / s;
            out[r][c] = if round { v.round() } else { v };
        }
    }
    out
}

/// n×n median filter (borders kept): the 50th percentile of the window, no new grey levels.
pub fn median(img: &Grid, n: usize) -> Grid {
    let h = n / 2;
    let rows = img.len();
    let cols = img.first().map_or(0, |r| r.len());
    let mut out = img.clone();
    if rows < n || cols < n {
        return out;
    }
    let mut win = Vec::with_capacity(n * n);
    for r in h..rows - h {
        for c in h..cols - h {
            win.clear();
            for row in &img[r - h..=r + h] {
                win.extend_from_slice(&row[c - h..=c + h]);
            }
            win.sort_by(f64::total_cmp);
            out[r][c] = win[win.len() / 2];
        }
    }
    out
}

/// Median of a list (odd length: the middle value; even: the lower middle).
pub fn median_of(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[(v.len() - 1) / 2]
}

/// The book's masks (Figs. 11.31, 11.37, 11.38, 11.42, Eq. 11.18; Sobel/Prewitt/Roberts standard).
pub mod masks {
    use super::Grid;
    fn g(rows: &[&[f64]]) -> Grid {
        rows.iter().map(|r| r.to_vec()).collect()
    }
    pub fn mean3() -> Grid {
        g(&[&[1.0, 1.0, 1.0], &[1.0, 1.0, 1.0], &[1.0, 1.0, 1.0]])
    }
    pub fn mean5() -> Grid {
        vec![vec![1.0; 5]; 5]
    }
    pub fn gaussian3() -> Grid {
        g(&[&[1.0, 2.0, 1.0], &[2.0, 4.0, 2.0], &[1.0, 2.0, 1.0]])
    }
    pub fn gaussian5() -> Grid {
        let k = [1.0, 4.0, 6.0, 4.0, 1.0];
        k.iter().map(|a| k.iter().map(|b| a * b).collect()).collect()
    }
    pub fn laplacian_1() -> Grid {
        g(&[&[-1.0, 0.0, -1.0], &[0.0, 4.0, 0.0], &[-1.0, 0.0, -1.0]])
    }
    pub fn laplacian_2() -> Grid {
        g(&[&[-1.0, -1.0, -1.0], &[-1.0, 8.0, -1.0], &[-1.0, -1.0, -1.0]])
    }
    pub fn laplacian_0_90() -> Grid {
        g(&[&[0.0, 1.0, 0.0], &[1.0, -4.0, 1.0], &[0.0, 1.0, 0.0]])
    }
    pub fn laplacian_45() -> Grid {
        g(&[&[1.0, 0.0, 1.0], &[0.0, -4.0, 0.0], &[1.0, 0.0, 1.0]])
    }
    pub fn sobel_x() -> Grid {
        g(&[&[-1.0, 0.0, 1.0], &[-2.0, 0.0, 2.0], &[-1.0, 0.0, 1.0]])
    }
    pub fn sobel_y() -> Grid {
        g(&[&[-1.0, -2.0, -1.0], &[0.0, 0.0, 0.0], &[1.0, 2.0, 1.0]])
    }
    pub fn prewitt_x() -> Grid {
        g(&[&[-1.0, 0.0, 1.0], &[-1.0, 0.0, 1.0], &[-1.0, 0.0, 1.0]])
    }
    pub fn prewitt_y() -> Grid {
        g(&[&[-1.0, -1.0, -1.0], &[0.0, 0.0, 0.0], &[1.0, 1.0, 1.0]])
    }
}

/// Gradient magnitude √(Gx² + Gy²) from a mask pair (Sobel or Prewitt), border zero.
pub fn gradient_magnitude(img: &Grid, gx: &Grid, gy: &Grid) -> Grid {
    let a = convolve(img, gx, Border::Zero, false);
    let b = convolve(img, gy, Border::Zero, false);
    a.iter()
        .zip(&b)
        .map(|(ra, rb)| ra.iter().zip(rb).map(|(x, y)| x.hypot(*y)).collect())
        .collect()
}

/// Roberts cross: √((I[r][c] − I[r+1][c+1])² + (I[r][c+1] − I[r+1][c])²); last row/column 0.
pub fn roberts(img: &Grid) -> Grid {
    let rows = img.len();
    let cols = img.first().map_or(0, |r| r.len());
    let mut out = vec![vec![0.0; cols]; rows];
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols.saturating_sub(1) {
            out[r][c] = (img[r][c] - img[r + 1][c + 1]).hypot(img[r][c + 1] - img[r + 1][c]);
        }
    }
    out
}

/// The book's fixed threshold: below t → 0, at or above t → 1 (the tie goes to 1; documented choice).
pub fn threshold(img: &Grid, t: f64) -> Vec<Vec<bool>> {
    img.iter().map(|r| r.iter().map(|&v| v >= t).collect()).collect()
}

/// Connectivity rules of Eqs. 11.6–11.10.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connectivity {
    Plus4,
    Cross4,
    H6,
    V6,
    Eight,
}

impl Connectivity {
    /// Neighbour offsets (d_row, d_col).
    pub fn offsets(self) -> &'static [(i64, i64)] {
        match self {
            Connectivity::Plus4 => &[(0, 1), (0, -1), (1, 0), (-1, 0)],
            Connectivity::Cross4 => &[(1, 1), (-1, 1), (1, -1), (-1, -1)],
            Connectivity::H6 => &[(-1, -1), (-1, 0), (-1, 1), (1, -1), (1, 0), (1, 1)],
            Connectivity::V6 => &[(-1, -1), (0, -1), (1, -1), (-1, 1), (0, 1), (1, 1)],
            Connectivity::Eight => &[
                (-1, -1),
                (-1, 0),
                (-1, 1),
                (0, -1),
                (0, 1),
                (1, -1),
                (1, 0),
                (1, 1),
            ],
        }
    }
}

/// Region growing (§11.16): raster-scan for a nucleus, grow with a stack. Labels 1, 2, … in raster order
/// of their first pixel; 0 is background.
pub fn label(bin: &[Vec<bool>], conn: Connectivity) -> (Vec<Vec<u32>>, u32) {
    let rows = bin.len();
    let cols = bin.first().map_or(0, |r| r.len());
    let mut lab = vec![vec![0u32; cols]; rows];
    let mut next = 0;
    let mut stack = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            if !bin[r][c] || lab[r][c] != 0 {
                continue;
            }
            next += 1;
            lab[r][c] = next;
            stack.push((r, c));
            while let Some((pr, pc)) = stack.pop() {
                for &(dr, dc) in conn.offsets() {
                    let (nr, nc) = (pr as i64 + dr, pc as i64 + dc);
                    if nr < 0 || nc < 0 || nr >= rows as i64 || nc >= cols as i64 {
                        continue;
                    }
                    let (nr, nc) = (nr as usize, nc as usize);
                    if bin[nr][nc] && lab[nr][nc] == 0 {
                        lab[nr][nc] = next;
                        stack.push((nr, nc));
                    }
                }
            }
        }
    }
    (lab, next)
}

fn neighbours8(bin: &[Vec<bool>], r: usize, c: usize, outside: bool) -> impl Iterator<Item = bool> + '_ {
    let rows = bin.len() as i64;
    let cols = bin.first().map_or(0, |x| x.len()) as i64;
    Connectivity::Eight.offsets().iter().map(move |&(dr, dc)| {
        let (nr, nc) = (r as i64 + dr, c as i64 + dc);
        if nr < 0 || nc < 0 || nr >= rows || nc >= cols {
            outside
        } else {
            bin[nr as usize][nc as usize]
        }
    })
}

/// Dilation (§11.18): background pixels 8-connected to the foreground become foreground.
pub fn dilate(bin: &[Vec<bool>]) -> Vec<Vec<bool>> {
    (0..bin.len())
        .map(|r| {
            (0..bin[r].len())
                .map(|c| bin[r][c] || neighbours8(bin, r, c, false).any(|v| v))
                .collect()
        })
        .collect()
}

/// Erosion: foreground pixels 8-connected to a background pixel are removed (outside counts as
/// background).
pub fn erode(bin: &[Vec<bool>]) -> Vec<Vec<bool>> {
    (0..bin.len())
        .map(|r| {
            (0..bin[r].len())
                .map(|c| bin[r][c] && neighbours8(bin, r, c, false).all(|v| v))
                .collect()
        })
        .collect()
}

/// Open = erosion then dilation.
pub fn open(bin: &[Vec<bool>]) -> Vec<Vec<bool>> {
    dilate(&erode(bin))
}

/// Close = dilation then erosion.
pub fn close(bin: &[Vec<bool>]) -> Vec<Vec<bool>> {
    erode(&dilate(bin))
}

/// Fills holes: background not 4-connected to the image border becomes foreground.
pub fn fill_holes(bin: &[Vec<bool>]) -> Vec<Vec<bool>> {
    let rows = bin.len();
    let cols = bin.first().map_or(0, |r| r.len());
    let inv: Vec<Vec<bool>> = bin.iter().map(|r| r.iter().map(|v| !v).collect()).collect();
    let (lab, _) = label(&inv, Connectivity::Plus4);
    let mut outside = std::collections::BTreeSet::new();
    for (r, row) in lab.iter().enumerate() {
        for (c, &l) in row.iter().enumerate() {
            if (r == 0 || c == 0 || r + 1 == rows || c + 1 == cols) && l != 0 {
                outside.insert(l);
            }
        }
    }
    (0..rows)
        .map(|r| {
            (0..cols)
                .map(|c| bin[r][c] || !outside.contains(&lab[r][c]))
                .collect()
        })
        .collect()
}

/// Skeleton by Zhang–Suen thinning: iterative erosion that stops where the thickness is one pixel.
pub fn skeleton(bin: &[Vec<bool>]) -> Vec<Vec<bool>> {
    let mut img = bin.to_vec();
    let rows = img.len();
    let cols = img.first().map_or(0, |r| r.len());
    let at = |img: &Vec<Vec<bool>>, r: i64, c: i64| {
        r >= 0 && c >= 0 && r < rows as i64 && c < cols as i64 && img[r as usize][c as usize]
    };
    loop {
        let mut changed = false;
        for step in 0..2 {
            let mut remove = Vec::new();
            for r in 0..rows as i64 {
                for c in 0..cols as i64 {
                    if !at(&img, r, c) {
                        continue;
                    }
                    // P2..P9 clockwise from north.
                    let p = [
                        at(&img, r - 1, c),
                        at(&img, r - 1, c + 1),
                        at(&img, r, c + 1),
                        at(&img, r + 1, c + 1),
                        at(&img, r + 1, c),
                        at(&img, r + 1, c - 1),
                        at(&img, r, c - 1),
                        at(&img, r - 1, c - 1),
                    ];
                    let b = p.iter().filter(|v| **v).count();
                    let a = (0..8).filter(|&i| !p[i] && p[(i + 1) % 8]).count();
                    let (c1, c2) = if step == 0 {
                        (p[0] && p[2] && p[4], p[2] && p[4] && p[6])
                    } else {
                        (p[0] && p[2] && p[6], p[0] && p[4] && p[6])
                    };
                    if (2..=6).contains(&b) && a == 1 && !c1 && !c2 {
                        remove.push((r as usize, c as usize));
                    }
                }
            }
            changed |= !remove.is_empty();
            for (r, c) in remove {
                img[r][c] = false;
            }
        }
        if !changed {
            return img;
        }
    }
}

/// The book's left-right boundary search (Table 11.1): on an on-pixel turn left, on an off-pixel turn
/// right, step. Returns the on-pixels in first-visit order (row, col). Stops when the start pixel is
/// re-entered in the start direction (Jacob's criterion, which the book's "first pixel reached" can miss).
pub fn left_right_trace(bin: &[Vec<bool>]) -> Vec<(usize, usize)> {
    let rows = bin.len() as i64;
    let cols = bin.first().map_or(0, |r| r.len()) as i64;
    let on = |r: i64, c: i64| r >= 0 && c >= 0 && r < rows && c < cols && bin[r as usize][c as usize];
    let Some(start) = (0..rows)
        .flat_map(|r| (0..cols).map(move |c| (r, c)))
        .find(|&(r, c)| on(r, c))
    else {
        return Vec::new();
    };
    // Directions as (d_row, d_col); start arriving "moving right" (+V).
    let (mut r, mut c) = start;
    let mut d: (i64, i64) = (0, 1);
    let mut out: Vec<(usize, usize)> = Vec::new();
    let limit = 4 * (rows * cols + 4);
    for step in 0..limit {
        if on(r, c) {
            if !out.contains(&(r as usize, c as usize)) {
                out.push((r as usize, c as usize));
            }
            d = (-d.1, d.0); // turn left: (0,1) → (−1,0)
        } else {
            d = (d.1, -d.0); // turn right: (0,1) → (1,0)
        }
        r += d.0;
        c += d.1;
        if step > 0 && (r, c) == start && d == (0, 1) {
            break;
        }
    }
    out
}

/// Hough transform in the book's (m, c) plane (§11.15): every point (x, y) is the line c = −x·m + y;
/// returns the (m, c) where the most lines meet (within `tol`) and the indices of those points.
/// Ties: the intersection with the smallest m, then c.
pub fn hough_mc(points: &[(f64, f64)], tol: f64) -> Option<((f64, f64), Vec<usize>)> {
    let mut best: Option<((f64, f64), Vec<usize>)> = None;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            let (x1, y1) = points[i];
            let (x2, y2) = points[j];
            if (x1 - x2).abs() < 1e-12 {
                continue; // parallel lines in (m, c): a vertical image line
            }
            let m = (y2 - y1) / (x2 - x1);
            let c = y1 - m * x1;
            let on: Vec<usize> = (0..points.len())
                .filter(|&k| (points[k].1 - points[k].0 * m - c).abs() <= tol * (1.0 + points[k].0.abs()))
                .collect();
            let better = match &best {
                None => true,
                Some(((bm, bc), b)) => on.len() > b.len() || (on.len() == b.len() && (m, c) < (*bm, *bc)),
            };
            if better {
                best = Some(((m, c), on));
            }
        }
    }
    best
}

/// (r, θ) Hough on a binary image: r = x cos θ + y sin θ with x = column, y = row; θ in [0, π) at
/// `theta_steps`, r at 1 px. Returns the strongest lines (votes, r_px, θ_rad), most votes first.
pub fn hough_lines(bin: &[Vec<bool>], theta_steps: usize, top: usize) -> Vec<(u32, f64, f64)> {
    let rows = bin.len();
    let cols = bin.first().map_or(0, |r| r.len());
    let rmax = ((rows * rows + cols * cols) as f64).sqrt().ceil() as i64;
    let nr = (2 * rmax + 1) as usize;
    let mut acc = vec![0u32; nr * theta_steps];
    let trig: Vec<(f64, f64)> = (0..theta_steps)
        .map(|t| (std::f64::consts::PI * t as f64 / theta_steps as f64).sin_cos())
        .collect();
    for (y, row) in bin.iter().enumerate() {
        for (x, &v) in row.iter().enumerate() {
            if v {
                for (t, &(s, c)) in trig.iter().enumerate() {
                    let r = (x as f64 * c + y as f64 * s).round() as i64 + rmax;
                    acc[r as usize * theta_steps + t] += 1;
                }
            }
        }
    }
    let mut cells: Vec<(u32, f64, f64)> = acc
        .iter()
        .enumerate()
        .filter(|(_, &v)| v > 0)
        .map(|(i, &v)| {
            (
                v,
                (i / theta_steps) as f64 - rmax as f64,
                std::f64::consts::PI * (i % theta_steps) as f64 / theta_steps as f64,
            )
        })
        .collect();
    cells.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)).then(a.2.total_cmp(&b.2)));
    cells.truncate(top);
    cells
}
