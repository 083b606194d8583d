//! Ground-truth scene renderer: planar scenes through the project's own camera model (distortion
//! included), so the truth is exactly what was rendered.
//!
//! A scene is a textured work plane (`camera_from_plane`) with parts lying on it: each part's top face
//! is drawn at its thickness above the plane (side walls are not drawn), antialiased by n×n
//! supersampling per pixel. Then illumination gradient, Gaussian blur, Gaussian noise and optional JPEG
//! compression. Rays come from an undistortion map built once per camera ([`RayMap`]).

use crate::geometry::camera::CameraModel;
use crate::geometry::frames::{Camera, Object, Plane, Transform};
use crate::geometry::rays::RayMap;
use crate::parts::{Part, PartLibrary};
use crate::vision::{GreyImage, TagFamily};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A part placed on the plane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    pub part: String,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_deg: f64,
}

/// An AprilTag lying on the plane or on a part's top face (`height_m` above the plane). `size_m` is
/// the black square's side; the white quiet zone around it is drawn too. The tag's +y (the top of the
/// printed tag) is the placement's +y rotated by `theta_deg`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagPlacement {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_deg: f64,
    pub size_m: f64,
    #[serde(default)]
    pub height_m: f64,
}

impl TagPlacement {
    /// The decal that draws this tag of `family`.
    pub fn decal(&self, family: TagFamily) -> Result<Decal, RenderError> {
        if !(self.size_m.is_finite() && self.size_m > 0.0) {
            return Err(RenderError::Bad(format!("tag {}: size_m must be > 0", self.id)));
        }
        let (image, total, border) = crate::vision::tags::tag_image(family, self.id)?;
        let side = self.size_m * total as f64 / border as f64;
        Ok(Decal {
            image,
            x_m: self.x_m,
            y_m: self.y_m,
            theta_deg: self.theta_deg,
            size_m: [side, side],
            height_m: self.height_m,
        })
    }
}

/// Ground truth of one rendered tag.
#[derive(Debug, Clone, Serialize)]
pub struct TruthTag {
    pub id: u32,
    pub size_m: f64,
    /// 4×4 row-major, metres.
    pub camera_from_tag: [[f64; 4]; 4],
}

/// Renders parts and tags of `family`; the truth lists both.
pub fn render_with_tags(
    stage: &Stage,
    placements: &[Placement],
    tags: &[TagPlacement],
    family: TagFamily,
    look: &Look,
    seed: u64,
) -> Result<(GreyImage, Truth), RenderError> {
    let decals = tags
        .iter()
        .map(|t| t.decal(family))
        .collect::<Result<Vec<_>, _>>()?;
    let (img, mut truth) = render(stage, placements, &decals, look, seed)?;
    truth.tags = tags
        .iter()
        .zip(&decals)
        .map(|(t, d)| TruthTag {
            id: t.id,
            size_m: t.size_m,
            camera_from_tag: (stage.camera_from_plane * d.plane_from_decal()).to_rows(),
        })
        .collect();
    Ok((img, truth))
}

/// Image-formation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Look {
    /// Plane grey level at the image centre.
    pub plane_grey: f64,
    /// Illumination gradient: grey-level change from the left to the right image edge.
    pub gradient: f64,
    /// Amplitude of the plane's texture (a smooth wood-like pattern), grey levels.
    pub texture: f64,
    pub noise_sigma: f64,
    pub blur_sigma_px: f64,
    /// 0 = PNG, 1–100 = JPEG quality.
    pub jpeg_quality: u8,
    /// n×n samples per pixel.
    pub supersample: u32,
    /// Uneven light on everything (plane and parts): grey-level change from the left to the right
    /// image edge (90 = ±45 about the centre). `gradient` above shades the plane only.
    #[serde(default)]
    pub light_gradient: f64,
    /// Vignetting: grey levels lost at the image corners (quadratic in the distance from the centre).
    #[serde(default)]
    pub vignetting: f64,
    /// When set, every part's grey is the plane's plus this (low-contrast parts), not the library's.
    #[serde(default)]
    pub part_contrast: Option<f64>,
    /// A soft shadow over everything (the robot's arm, a person): a band of lost light.
    #[serde(default)]
    pub shadow: Option<Shadow>,
}

/// A straight band of shadow across the image, with soft edges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shadow {
    /// Fraction of the light lost in the band's core (0–1): every grey there is scaled by 1 − depth.
    pub depth: f64,
    /// A point on the band's centre line (px).
    pub center_px: [f64; 2],
    /// Direction of the band (deg, from image +x toward +y).
    pub angle_deg: f64,
    /// Full width of the core (px).
    pub width_px: f64,
    /// Width of each soft edge, over which the shadow fades out (raised cosine, px).
    pub softness_px: f64,
}

impl Shadow {
    /// The fraction of the light lost at pixel (u, v).
    fn at(&self, u: f64, v: f64) -> f64 {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        // Distance from the centre line (its normal is (−sin, cos)).
        let d = (-(u - self.center_px[0]) * s + (v - self.center_px[1]) * c).abs() - 0.5 * self.width_px;
        let f = if d <= 0.0 {
            1.0
        } else if d >= self.softness_px {
            0.0
        } else {
            0.5 * (1.0 + (std::f64::consts::PI * d / self.softness_px.max(1e-9)).cos())
        };
        self.depth.clamp(0.0, 1.0) * f
    }
}

impl Default for Look {
    fn default() -> Self {
        Look {
            plane_grey: 60.0,
            gradient: 20.0,
            texture: 4.0,
            noise_sigma: 2.0,
            blur_sigma_px: 0.7,
            jpeg_quality: 0,
            supersample: 3,
            light_gradient: 0.0,
            vignetting: 0.0,
            part_contrast: None,
            shadow: None,
        }
    }
}

/// A flat image lying on the plane (a printed tag, a label): `image` spans `size_m` = [width, height]
/// centred at (x_m, y_m), rotated by `theta_deg`, at `height_m` above the plane; image +x along the
/// decal's x, image rows run toward the decal's −y (so the image's top edge is the decal's +y edge).
#[derive(Debug, Clone)]
pub struct Decal {
    pub image: GreyImage,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_deg: f64,
    pub size_m: [f64; 2],
    pub height_m: f64,
}

impl Decal {
    /// ^plane T_decal: the decal frame (origin at its centre, z out of the plane).
    pub fn plane_from_decal(&self) -> Transform<Plane, crate::geometry::frames::Any> {
        Transform::from_parts_unchecked(
            crate::geometry::frames::rz(self.theta_deg.to_radians()),
            Vector3::new(self.x_m, self.y_m, self.height_m),
        )
    }
}

/// Ground truth of one rendered part.
#[derive(Debug, Clone, Serialize)]
pub struct TruthPart {
    pub part: String,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_deg: f64,
    /// 4×4 row-major, metres.
    pub camera_from_object: [[f64; 4]; 4],
    /// Projection of the object origin (top-face centroid), OpenCV pixel convention.
    pub centroid_px: [f64; 2],
}

/// Ground truth of an image.
#[derive(Debug, Clone, Serialize)]
pub struct Truth {
    pub camera_from_plane: [[f64; 4]; 4],
    pub parts: Vec<TruthPart>,
    /// Filled by [`render_with_tags`]; empty for bare decals.
    pub tags: Vec<TruthTag>,
    pub seed: u64,
    /// The joints at capture the image was rendered for (eye-in-hand scenes; absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub capture_deg: Option<Vec<f64>>,
}

/// A deterministic random source (SplitMix64 + Box–Muller), so scenes need no extra crates.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Pixel box (u0, v0, u1, v1), 2 px margin, clipped to the image, of camera-frame points' projections.
fn pixel_box(
    camera: &CameraModel,
    pts_camera: impl Iterator<Item = Vector3<f64>>,
    w: usize,
    h: usize,
) -> Result<(usize, usize, usize, usize), crate::geometry::camera::CameraError> {
    let mut bb = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for pc in pts_camera {
        let px = camera.project(&pc)?;
        bb = [bb[0].min(px.x), bb[1].min(px.y), bb[2].max(px.x), bb[3].max(px.y)];
    }
    let lo = |v: f64| (v.floor() as i64 - 2).max(0) as usize;
    let hi = |v: f64, n: usize| ((v.ceil() as i64 + 2).max(0) as usize).min(n - 1);
    Ok((lo(bb[0]), lo(bb[1]), hi(bb[2], w), hi(bb[3], h)))
}

/// What turns a pixel sub-sample into a ray in the plane frame.
struct Sampler<'a> {
    rays: &'a RayMap,
    /// ^plane R_camera and the camera origin in the plane frame.
    rot: nalgebra::Matrix3<f64>,
    origin: Vector3<f64>,
    /// n×n samples per pixel.
    n: usize,
}

/// Plane-frame (x, y) where the rays of pixel (u, v)'s n×n sub-samples meet the plane z = `height_m`.
fn plane_samples<'a>(
    sp: &'a Sampler,
    u: usize,
    v: usize,
    height_m: f64,
) -> impl Iterator<Item = (f64, f64)> + 'a {
    let n = sp.n;
    (0..n * n).map(move |k| {
        let (sx, sy) = (k % n, k / n);
        let su = u as f64 - 0.5 + (sx as f64 + 0.5) / n as f64;
        let sv = v as f64 - 0.5 + (sy as f64 + 0.5) / n as f64;
        let [x, y] = sp.rays.at(su, sv);
        let d = sp.rot * Vector3::new(x, y, 1.0);
        let t = (height_m - sp.origin.z) / d.z;
        (sp.origin.x + t * d.x, sp.origin.y + t * d.y)
    })
}

fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut c = false;
    let n = poly.len();
    let mut j = n - 1;
    for i in 0..n {
        let (xi, yi) = (poly[i][0], poly[i][1]);
        let (xj, yj) = (poly[j][0], poly[j][1]);
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            c = !c;
        }
        j = i;
    }
    c
}

fn part_contains(p: &Part, x: f64, y: f64) -> bool {
    inside(&p.outer, x, y) && !p.holes.iter().any(|h| inside(h, x, y))
}

/// Errors of rendering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    #[error("unknown part `{0}` in the scene")]
    UnknownPart(String),
    #[error("camera: {0}")]
    Camera(#[from] crate::geometry::camera::CameraError),
    #[error("image: {0}")]
    Vision(#[from] crate::vision::VisionError),
    #[error("bad scene: {0}")]
    Bad(String),
}

/// What stays fixed across the images of a scene set.
#[derive(Clone, Copy)]
pub struct Stage<'a> {
    pub camera: &'a CameraModel,
    pub rays: &'a RayMap,
    pub camera_from_plane: Transform<Camera, Plane>,
    pub library: &'a PartLibrary,
}

impl<'a> Stage<'a> {
    /// The stage of a cell whose work plane is fixed in the camera (builds the cell's ray map on
    /// first use); an eye-in-hand cell needs [`Stage::at`].
    pub fn of(cell: &'a crate::config::Cell) -> Result<Self, RenderError> {
        Stage::at(cell, None)
    }

    /// The stage of a cell seen at joint state `capture` (rad / m; eye-in-hand cells need it).
    pub fn at(cell: &'a crate::config::Cell, capture: Option<&[f64]>) -> Result<Self, RenderError> {
        Ok(Stage {
            camera: &cell.camera,
            rays: cell.rays()?,
            camera_from_plane: cell
                .camera_from_plane(capture)
                .map_err(|e| RenderError::Bad(e.to_string()))?,
            library: &cell.parts,
        })
    }
}

/// Renders one image and its ground truth.
pub fn render(
    stage: &Stage,
    placements: &[Placement],
    decals: &[Decal],
    look: &Look,
    seed: u64,
) -> Result<(GreyImage, Truth), RenderError> {
    render_in(stage, placements, decals, look, seed, None)
}

/// As [`render`], but only the pixels of `window` = (x, y, width, height) are formed (plane, parts,
/// decals, noise); the rest of the image stays black. For tests that look at one small object in a
/// full-size frame: the window's pixels have the statistics of a full render (its noise is another
/// draw of the same distribution), at a fraction of the cost. Callers keep a margin of a few pixels
/// between what they analyse and the window's edge (blur reaches across it). `None` renders the
/// whole frame, byte for byte as [`render`].
pub fn render_in(
    stage: &Stage,
    placements: &[Placement],
    decals: &[Decal],
    look: &Look,
    seed: u64,
    window: Option<(usize, usize, usize, usize)>,
) -> Result<(GreyImage, Truth), RenderError> {
    let Stage {
        camera,
        rays,
        camera_from_plane,
        library,
    } = *stage;
    if rays.width != camera.width_px as usize || rays.height != camera.height_px as usize {
        return Err(RenderError::Bad("ray map does not belong to this camera".into()));
    }
    let (w, h) = (rays.width, rays.height);
    let plane_from_camera = camera_from_plane.inverse();
    let o = *plane_from_camera.translation();
    let rot = *plane_from_camera.rotation();
    let n = look.supersample.clamp(1, 8) as usize;
    let sampler = Sampler {
        rays,
        rot,
        origin: o,
        n,
    };
    let (wx0, wy0, wx1, wy1) = formed_region(window, w, h)?;
    let mut canvas = Canvas {
        camera,
        camera_from_plane,
        sampler,
        w,
        h,
        wx0,
        wy0,
        wx1,
        wy1,
        img: vec![0.0f64; w * h],
    };
    canvas.draw_plane(look);
    let mut truth = Vec::new();
    for pl in placements {
        let part = library
            .get(&pl.part)
            .ok_or_else(|| RenderError::UnknownPart(pl.part.clone()))?;
        truth.push(canvas.draw_part(pl, part, look)?);
    }
    for dc in decals {
        canvas.draw_decal(dc)?;
    }
    canvas.light(look);
    let out = canvas.exposed(look, seed)?;
    Ok((
        out,
        Truth {
            camera_from_plane: camera_from_plane.to_rows(),
            parts: truth,
            tags: vec![],
            seed,
            capture_deg: None,
        },
    ))
}

/// Inclusive pixel bounds (x0, y0, x1, y1) of the formed region: the `window` (clipped to the
/// image), else the whole image.
fn formed_region(
    window: Option<(usize, usize, usize, usize)>,
    w: usize,
    h: usize,
) -> Result<(usize, usize, usize, usize), RenderError> {
    Ok(match window {
        None => (0, 0, w - 1, h - 1),
        Some((x, y, ww, wh)) => {
            if ww == 0 || wh == 0 || x >= w || y >= h {
                return Err(RenderError::Bad("render window outside the image".into()));
            }
            (x, y, (x + ww - 1).min(w - 1), (y + wh - 1).min(h - 1))
        }
    })
}

/// The float image being formed, with what drawing into it needs.
struct Canvas<'a> {
    camera: &'a CameraModel,
    camera_from_plane: Transform<Camera, Plane>,
    sampler: Sampler<'a>,
    w: usize,
    h: usize,
    /// Inclusive pixel bounds of the formed region.
    wx0: usize,
    wy0: usize,
    wx1: usize,
    wy1: usize,
    /// Grey levels, row-major, `w × h`.
    img: Vec<f64>,
}

impl Canvas<'_> {
    /// The textured, gradient-lit plane: the pixel-centre ray meets z = 0 for the texture.
    fn draw_plane(&mut self, look: &Look) {
        let (w, o, rot) = (self.w, self.sampler.origin, self.sampler.rot);
        for v in self.wy0..=self.wy1 {
            for u in self.wx0..=self.wx1 {
                let [x, y] = self.sampler.rays.at(u as f64, v as f64);
                let d = rot * Vector3::new(x, y, 1.0);
                let t = -o.z / d.z;
                let (px, py) = (o.x + t * d.x, o.y + t * d.y);
                let tex = look.texture * ((px * 180.0).sin() * 0.6 + (py * 97.0 + px * 23.0).sin() * 0.4);
                let grad = look.gradient * (u as f64 / (w - 1).max(1) as f64 - 0.5);
                self.img[v * w + u] = look.plane_grey + grad + tex;
            }
        }
    }

    /// A part's top face at placement `pl`, antialiased by its sub-samples; returns its truth.
    fn draw_part(&mut self, pl: &Placement, part: &Part, look: &Look) -> Result<TruthPart, RenderError> {
        let (camera, w, h, n) = (self.camera, self.w, self.h, self.sampler.n);
        let th = pl.theta_deg.to_radians();
        let (s, c) = th.sin_cos();
        let hgt = part.thickness_m;
        let camera_from_object: Transform<Camera, Object> =
            crate::perception::camera_from_object(&self.camera_from_plane, [pl.x_m, pl.y_m], th, hgt);
        // Image bounding box from the projected outline.
        let (u0, v0, u1, v1) = pixel_box(
            camera,
            part.outer
                .iter()
                .map(|q| camera_from_object.transform_point(&Vector3::new(q[0], q[1], 0.0))),
            w,
            h,
        )?;
        let grey = look
            .part_contrast
            .map(|c| look.plane_grey + c)
            .unwrap_or(part.grey as f64);
        for v in v0.max(self.wy0)..=v1.min(self.wy1) {
            for u in u0.max(self.wx0)..=u1.min(self.wx1) {
                let mut hits = 0;
                for (px, py) in plane_samples(&self.sampler, u, v, hgt) {
                    let (px, py) = (px - pl.x_m, py - pl.y_m);
                    // Plane → object: rotate by −θ.
                    let (ox, oy) = (c * px + s * py, -s * px + c * py);
                    if part_contains(part, ox, oy) {
                        hits += 1;
                    }
                }
                if hits > 0 {
                    let f = hits as f64 / (n * n) as f64;
                    let i = v * w + u;
                    self.img[i] = self.img[i] * (1.0 - f) + grey * f;
                }
            }
        }
        let cpx = camera.project(camera_from_object.translation())?;
        Ok(TruthPart {
            part: pl.part.clone(),
            x_m: pl.x_m,
            y_m: pl.y_m,
            theta_deg: pl.theta_deg,
            camera_from_object: camera_from_object.to_rows(),
            centroid_px: [cpx.x, cpx.y],
        })
    }

    /// A decal's image, sampled nearest-neighbour at each sub-sample that falls on it.
    fn draw_decal(&mut self, dc: &Decal) -> Result<(), RenderError> {
        let (camera, w, h, n) = (self.camera, self.w, self.h, self.sampler.n);
        let (s, c) = dc.theta_deg.to_radians().sin_cos();
        let [dw, dh] = dc.size_m;
        if !(dw > 0.0 && dh > 0.0) || dc.image.width == 0 || dc.image.height == 0 {
            return Err(RenderError::Bad(
                "decal needs a positive size and a non-empty image".into(),
            ));
        }
        let camera_from_decal = self.camera_from_plane * dc.plane_from_decal();
        let corners = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)];
        let (u0, v0, u1, v1) = pixel_box(
            camera,
            corners
                .iter()
                .map(|(ex, ey)| camera_from_decal.transform_point(&Vector3::new(ex * dw, ey * dh, 0.0))),
            w,
            h,
        )?;
        let (iw, ih) = (dc.image.width as f64, dc.image.height as f64);
        for v in v0.max(self.wy0)..=v1.min(self.wy1) {
            for u in u0.max(self.wx0)..=u1.min(self.wx1) {
                let mut acc = 0.0;
                let mut hits = 0;
                for (px, py) in plane_samples(&self.sampler, u, v, dc.height_m) {
                    let (px, py) = (px - dc.x_m, py - dc.y_m);
                    let (lx, ly) = (c * px + s * py, -s * px + c * py);
                    let (fx, fy) = (lx / dw + 0.5, 0.5 - ly / dh);
                    if (0.0..1.0).contains(&fx) && (0.0..1.0).contains(&fy) {
                        let (ix, iy) = ((fx * iw) as usize, (fy * ih) as usize);
                        acc += dc
                            .image
                            .get(ix.min(dc.image.width - 1), iy.min(dc.image.height - 1))
                            as f64;
                        hits += 1;
                    }
                }
                if hits > 0 {
                    let f = hits as f64 / (n * n) as f64;
                    let i = v * w + u;
                    self.img[i] = self.img[i] * (1.0 - f) + (acc / hits as f64) * f;
                }
            }
        }
        Ok(())
    }

    /// Uneven light, vignetting and the shadow, on everything drawn.
    fn light(&mut self, look: &Look) {
        let (w, h) = (self.w, self.h);
        if look.light_gradient != 0.0 || look.vignetting != 0.0 {
            // The light falls on everything: added after the plane, parts and decals are drawn.
            let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
            let r2max = cx * cx + cy * cy;
            for v in self.wy0..=self.wy1 {
                for u in self.wx0..=self.wx1 {
                    let (dx, dy) = (u as f64 - cx, v as f64 - cy);
                    self.img[v * w + u] += look.light_gradient * (u as f64 / (w - 1).max(1) as f64 - 0.5)
                        - look.vignetting * (dx * dx + dy * dy) / r2max.max(1.0);
                }
            }
        }
        if let Some(sh) = &look.shadow {
            for v in self.wy0..=self.wy1 {
                for u in self.wx0..=self.wx1 {
                    self.img[v * w + u] *= 1.0 - sh.at(u as f64, v as f64);
                }
            }
        }
    }

    /// The 8-bit image the camera delivers: blurred, with noise in the formed region, JPEG-compressed
    /// when the look says so.
    fn exposed(&self, look: &Look, seed: u64) -> Result<GreyImage, RenderError> {
        let (w, h, img) = (self.w, self.h, &self.img);
        let mut out = GreyImage {
            width: w,
            height: h,
            data: img.iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect(),
        };
        if look.blur_sigma_px > 0.0 {
            // Blur on the float image would be slightly more exact; blurring the 8-bit image is what a
            // camera's optics-then-ADC order approximates well enough at σ ≤ 2 grey levels of noise.
            let f = GreyImage {
                width: w,
                height: h,
                data: img.iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect(),
            };
            out = crate::vision::threshold::gaussian_blur(&f, look.blur_sigma_px)?;
        }
        if look.noise_sigma > 0.0 {
            let mut rng = Rng::new(seed.wrapping_mul(31).wrapping_add(7));
            for v in self.wy0..=self.wy1 {
                for p in &mut out.data[v * w + self.wx0..=v * w + self.wx1] {
                    *p = (*p as f64 + look.noise_sigma * rng.normal())
                        .round()
                        .clamp(0.0, 255.0) as u8;
                }
            }
        }
        if look.jpeg_quality > 0 {
            let bytes = crate::vision::encode_jpeg(&out, look.jpeg_quality)?;
            out = crate::vision::decode_grey(&bytes)?;
        }
        Ok(out)
    }
}

/// Draws `count` non-overlapping placements of random library parts inside the plane rectangle
/// |x| ≤ half_x, |y| ≤ half_y (bounding circles kept `gap_m` apart).
pub fn random_placements(
    library: &PartLibrary,
    count: usize,
    half_extent_m: [f64; 2],
    gap_m: f64,
    rng: &mut Rng,
) -> Vec<Placement> {
    let mut out: Vec<(Placement, f64)> = Vec::new();
    let mut tries = 0;
    while out.len() < count && tries < 10_000 {
        tries += 1;
        let part = &library.parts[(rng.next_u64() % library.parts.len() as u64) as usize];
        let r = part.outer.iter().map(|q| q[0].hypot(q[1])).fold(0.0, f64::max);
        let x = rng.range(-half_extent_m[0] + r, half_extent_m[0] - r);
        let y = rng.range(-half_extent_m[1] + r, half_extent_m[1] - r);
        if out
            .iter()
            .any(|(p, rr)| (p.x_m - x).hypot(p.y_m - y) < r + rr + gap_m)
        {
            continue;
        }
        out.push((
            Placement {
                part: part.name.clone(),
                x_m: x,
                y_m: y,
                theta_deg: rng.range(-180.0, 180.0),
            },
            r,
        ));
    }
    out.into_iter().map(|(p, _)| p).collect()
}

/// A scene file (TOML): the cell that provides camera, plane and parts, the look, fixed objects and
/// the random-placement settings used with `--count`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Path of the cell file, relative to the scene file.
    pub cell: std::path::PathBuf,
    #[serde(default)]
    pub look: Look,
    #[serde(default)]
    pub objects: Vec<Placement>,
    /// Tags of the cell's family, drawn in every image (also with random part placements).
    #[serde(default)]
    pub tags: Vec<TagPlacement>,
    #[serde(default)]
    pub random: RandomSpec,
    /// Eye-in-hand cells: the joints at capture (revolute deg, prismatic m), which place the camera;
    /// written to each sidecar as `capture_deg`.
    pub capture_deg: Option<Vec<f64>>,
}

/// Random placements.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomSpec {
    pub parts_per_image: usize,
    pub half_extent_m: [f64; 2],
    pub gap_m: f64,
}

impl Default for RandomSpec {
    fn default() -> Self {
        RandomSpec {
            parts_per_image: 4,
            half_extent_m: [0.14, 0.08],
            gap_m: 0.01,
        }
    }
}
