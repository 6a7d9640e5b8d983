//! A small OpenCV renderer for scenes of textured planar quads: each visible quad is clipped
//! against the near plane, its texture warped into the image by the plane's homography, and
//! the quads painted far to near. Enough for fiducials that OpenCV detects, rooms whose image
//! moves consistently with the camera, and objects a policy can see.

use std::sync::Arc;

use mumi_session::Intrinsics;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use opencv::core::{self, Mat, Point, Rect, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use crate::{Error, Result};

fn cv(what: &'static str) -> impl Fn(opencv::Error) -> Error {
    move |source| Error::OpenCv { what, source }
}

/// A texture: an 8-bit BGR image and its mip levels (each half the size of the one before),
/// so that a quad far away samples a level near its size on screen instead of aliasing.
#[derive(Clone)]
pub struct Texture {
    levels: Arc<Vec<Mat>>,
}

impl std::fmt::Debug for Texture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Texture({}x{}, {} levels)",
            self.width(),
            self.height(),
            self.levels.len()
        )
    }
}

impl Texture {
    /// Wraps an 8-bit BGR (or grey, converted) image and builds its mip levels.
    pub fn new(mat: Mat) -> Result<Self> {
        let mut base = if mat.channels() == 1 {
            let mut bgr = Mat::default();
            imgproc::cvt_color_def(&mat, &mut bgr, imgproc::COLOR_GRAY2BGR)
                .map_err(cv("cvt_color"))?;
            bgr
        } else {
            mat
        };
        let mut levels = Vec::new();
        while base.cols().min(base.rows()) >= 16 {
            let mut down = Mat::default();
            imgproc::pyr_down_def(&base, &mut down).map_err(cv("pyr_down"))?;
            levels.push(std::mem::replace(&mut base, down));
        }
        levels.push(base);
        Ok(Self {
            levels: Arc::new(levels),
        })
    }

    /// A uniform colour (BGR).
    pub fn solid(bgr: [u8; 3]) -> Result<Self> {
        let mat = Mat::new_rows_cols_with_default(
            4,
            4,
            core::CV_8UC3,
            Scalar::new(bgr[0].into(), bgr[1].into(), bgr[2].into(), 0.0),
        )
        .map_err(cv("solid texture"))?;
        Self::new(mat)
    }

    /// Width of the full-resolution level, px.
    pub fn width(&self) -> i32 {
        self.levels[0].cols()
    }

    /// Height of the full-resolution level, px.
    pub fn height(&self) -> i32 {
        self.levels[0].rows()
    }

    /// The full-resolution image.
    pub fn mat(&self) -> &Mat {
        &self.levels[0]
    }

    /// The coarsest level that still has 1.5 texels per screen pixel along a quad spanning
    /// `screen_px` pixels.
    fn level_for(&self, screen_px: f64) -> &Mat {
        let mut best = &self.levels[0];
        for level in self.levels.iter() {
            if f64::from(level.cols()) >= screen_px * 1.5 {
                best = level;
            } else {
                break;
            }
        }
        best
    }
}

/// A textured rectangle in the world. Its own frame is the texture's: x along the texture's
/// columns, y along its rows, z = x × y pointing *behind* the visible face (like a camera
/// looking at it), origin at the texture's top-left corner.
#[derive(Debug, Clone)]
pub struct Quad {
    /// `world_from_quad`, m.
    pub world_from_quad: Isometry3<f64>,
    /// Extent along the quad's x, m.
    pub width_m: f64,
    /// Extent along the quad's y, m.
    pub height_m: f64,
    /// What it shows.
    pub texture: Texture,
    /// Whether the back face is drawn too.
    pub two_sided: bool,
    /// Subtracted from the quad's distance when painting far to near, m: a decal on a
    /// surface (the board on its wall, an object on its table) gets a positive bias so it is
    /// painted after the surface it lies on. Default 0.
    pub depth_bias_m: f64,
}

impl Quad {
    /// The four corners in the world, in texture order (top-left, top-right, bottom-right,
    /// bottom-left).
    pub fn corners_in_world(&self) -> [Point3<f64>; 4] {
        [
            (0.0, 0.0),
            (self.width_m, 0.0),
            (self.width_m, self.height_m),
            (0.0, self.height_m),
        ]
        .map(|(x, y)| self.world_from_quad * Point3::new(x, y, 0.0))
    }

    /// A quad whose visible face looks along `normal` (unit, the direction a viewer looks
    /// *from*), centred at `centre`, with its texture's "up" as close to `up` as possible.
    pub fn facing(
        centre: Point3<f64>,
        normal: Vector3<f64>,
        up: Vector3<f64>,
        width_m: f64,
        height_m: f64,
        texture: Texture,
    ) -> Self {
        let z = -normal.normalize(); // behind the visible face
        let y = (-up - z * (-up).dot(&z)).normalize(); // texture rows run down
        let x = y.cross(&z);
        let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        let origin = centre - x * (width_m / 2.0) - y * (height_m / 2.0);
        Self {
            world_from_quad: Isometry3::from_parts(
                origin.coords.into(),
                nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
            ),
            width_m,
            height_m,
            texture,
            two_sided: false,
            depth_bias_m: 0.0,
        }
    }

    /// The same quad painted as a decal, `bias_m` nearer than it is.
    pub fn with_depth_bias(mut self, bias_m: f64) -> Self {
        self.depth_bias_m = bias_m;
        self
    }
}

/// The six faces of an axis-aligned box (in its own frame) as quads.
pub fn box_quads(
    world_from_box: &Isometry3<f64>,
    size_m: Vector3<f64>,
    faces: &[Texture; 3],
) -> Vec<Quad> {
    let h = size_m / 2.0;
    let mut out = Vec::with_capacity(6);
    // (normal, up, width, height, texture index): top/bottom use texture 0, x faces 1, y faces 2.
    let faces_spec = [
        (Vector3::z(), Vector3::x(), size_m.y, size_m.x, 0),
        (-Vector3::z(), Vector3::x(), size_m.y, size_m.x, 0),
        (Vector3::x(), Vector3::z(), size_m.y, size_m.z, 1),
        (-Vector3::x(), Vector3::z(), size_m.y, size_m.z, 1),
        (Vector3::y(), Vector3::z(), size_m.x, size_m.z, 2),
        (-Vector3::y(), Vector3::z(), size_m.x, size_m.z, 2),
    ];
    for (n, up, w, hgt, t) in faces_spec {
        let centre = Point3::from(n.component_mul(&h));
        let local = Quad::facing(centre, n, up, w, hgt, faces[t].clone());
        out.push(Quad {
            world_from_quad: world_from_box * local.world_from_quad,
            ..local
        });
    }
    out
}

/// Near-plane distance for clipping, m.
const NEAR_M: f64 = 0.02;

/// Renders quads into an 8-bit BGR image of a pinhole camera (no distortion).
pub fn render(
    quads: &[&Quad],
    k: &Intrinsics,
    world_from_camera: &Isometry3<f64>,
    background: [u8; 3],
) -> Result<Mat> {
    let (w, h) = (k.width as i32, k.height as i32);
    let mut image = Mat::new_rows_cols_with_default(
        h,
        w,
        core::CV_8UC3,
        Scalar::new(
            background[0].into(),
            background[1].into(),
            background[2].into(),
            0.0,
        ),
    )
    .map_err(cv("image"))?;
    let camera_from_world = world_from_camera.inverse();
    for v in visible_quads(quads, k, &camera_from_world) {
        paint(&mut image, &v, k, &camera_from_world)?;
    }
    Ok(image)
}

/// A quad in view: its clipped outline in pixels, its nearest depth, and the distance it is
/// painted by (far to near).
struct Visible<'a> {
    quad: &'a Quad,
    pixels: Vec<Point>,
    z_min_m: f64,
    order_m: f64,
}

/// The pixel bounding box of an outline: (min x, max x, min y, max y).
fn bounds(pixels: &[Point]) -> (i32, i32, i32, i32) {
    pixels.iter().fold(
        (i32::MAX, i32::MIN, i32::MAX, i32::MIN),
        |(x0, x1, y0, y1), p| (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y)),
    )
}

/// The quads facing the camera and inside the image, clipped at the near plane, sorted far
/// to near.
fn visible_quads<'a>(
    quads: &[&'a Quad],
    k: &Intrinsics,
    camera_from_world: &Isometry3<f64>,
) -> Vec<Visible<'a>> {
    let (w, h) = (k.width as i32, k.height as i32);
    let mut visible: Vec<Visible> = Vec::new();
    for &quad in quads {
        let camera_from_quad = camera_from_world * quad.world_from_quad;
        // The camera centre in quad coordinates: the face is seen from z < 0.
        let eye = camera_from_quad.inverse() * Point3::origin();
        if !quad.two_sided && eye.z >= 0.0 {
            continue;
        }
        let corners: Vec<Point3<f64>> = quad
            .corners_in_world()
            .iter()
            .map(|p| camera_from_world * p)
            .collect();
        let clipped = clip_near(&corners);
        if clipped.len() < 3 {
            continue;
        }
        let pixels: Vec<Point> = clipped
            .iter()
            .map(|p| {
                let u = k.fx * p.x / p.z + k.cx;
                let v = k.fy * p.y / p.z + k.cy;
                Point::new(u.clamp(-1e6, 1e6) as i32, v.clamp(-1e6, 1e6) as i32)
            })
            .collect();
        let (min_x, max_x, min_y, max_y) = bounds(&pixels);
        if max_x < 0 || max_y < 0 || min_x >= w || min_y >= h {
            continue;
        }
        let centre = corners
            .iter()
            .fold(Vector3::zeros(), |acc, p| acc + p.coords)
            / 4.0;
        let z_min_m = clipped
            .iter()
            .map(|p| p.z)
            .fold(f64::INFINITY, f64::min)
            .max(NEAR_M);
        visible.push(Visible {
            quad,
            pixels,
            z_min_m,
            order_m: centre.norm() - quad.depth_bias_m,
        });
    }
    visible.sort_by(|a, b| b.order_m.total_cmp(&a.order_m));
    visible
}

/// Paints one visible quad: its texture (the mip level for its nearest on-screen width)
/// warped by the plane's homography into its bounding box, masked by its outline.
fn paint(
    image: &mut Mat,
    v: &Visible,
    k: &Intrinsics,
    camera_from_world: &Isometry3<f64>,
) -> Result<()> {
    let (w, h) = (k.width as i32, k.height as i32);
    let quad = v.quad;
    let camera_from_quad = camera_from_world * quad.world_from_quad;
    let r = camera_from_quad.rotation.to_rotation_matrix();
    let t = camera_from_quad.translation.vector;
    // The quad's width on screen where it is nearest: picks the mip level.
    let edge_px = k.fx * quad.width_m / v.z_min_m;
    let texture = quad.texture.level_for(edge_px);
    let sx = quad.width_m / f64::from(texture.cols());
    let sy = quad.height_m / f64::from(texture.rows());
    // texture pixel (u, v) → camera point R (u sx, v sy, 0) + t → image K p.
    let plane = Matrix3::from_columns(&[r.matrix().column(0) * sx, r.matrix().column(1) * sy, t]);
    let kmat = Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
    let homography = kmat * plane;

    let (min_x, max_x, min_y, max_y) = bounds(&v.pixels);
    let x0 = min_x.clamp(0, w - 1);
    let y0 = min_y.clamp(0, h - 1);
    let x1 = (max_x + 1).clamp(0, w);
    let y1 = (max_y + 1).clamp(0, h);
    if x1 <= x0 || y1 <= y0 {
        return Ok(());
    }
    let roi = Rect::new(x0, y0, x1 - x0, y1 - y0);
    let shift = Matrix3::new(
        1.0,
        0.0,
        -f64::from(x0),
        0.0,
        1.0,
        -f64::from(y0),
        0.0,
        0.0,
        1.0,
    );
    let hm = shift * homography;
    let hcv = Mat::from_slice_2d(&[
        [hm[(0, 0)], hm[(0, 1)], hm[(0, 2)]],
        [hm[(1, 0)], hm[(1, 1)], hm[(1, 2)]],
        [hm[(2, 0)], hm[(2, 1)], hm[(2, 2)]],
    ])
    .map_err(cv("homography"))?;
    let mut warped = Mat::default();
    imgproc::warp_perspective(
        texture,
        &mut warped,
        &hcv,
        Size::new(roi.width, roi.height),
        imgproc::INTER_LINEAR,
        core::BORDER_REPLICATE,
        Scalar::all(0.0),
    )
    .map_err(cv("warp_perspective"))?;
    let mut mask =
        Mat::new_rows_cols_with_default(roi.height, roi.width, core::CV_8UC1, Scalar::all(0.0))
            .map_err(cv("mask"))?;
    let outline: Vector<Point> = v
        .pixels
        .iter()
        .map(|p| Point::new(p.x - x0, p.y - y0))
        .collect();
    imgproc::fill_convex_poly(&mut mask, &outline, Scalar::all(255.0), imgproc::LINE_8, 0)
        .map_err(cv("fill_convex_poly"))?;
    let mut target = Mat::roi_mut(image, roi).map_err(cv("roi"))?;
    warped
        .copy_to_masked(&mut target, &mask)
        .map_err(cv("copy_to"))?;
    Ok(())
}

/// Sutherland-Hodgman clipping of a polygon (camera frame) against `z >= NEAR_M`.
fn clip_near(poly: &[Point3<f64>]) -> Vec<Point3<f64>> {
    let mut out = Vec::with_capacity(poly.len() + 2);
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (ina, inb) = (a.z >= NEAR_M, b.z >= NEAR_M);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let s = (NEAR_M - a.z) / (b.z - a.z);
            out.push(a + (b - a) * s);
        }
    }
    out
}

/// Encodes a BGR image as JPEG of a quality in 1..=100.
pub fn encode_jpeg(image: &Mat, quality: i32) -> Result<Vec<u8>> {
    let mut buf: Vector<u8> = Vector::new();
    let params: Vector<i32> = Vector::from_slice(&[
        opencv::imgcodecs::IMWRITE_JPEG_QUALITY,
        quality.clamp(1, 100),
    ]);
    opencv::imgcodecs::imencode(".jpg", image, &mut buf, &params).map_err(cv("imencode"))?;
    Ok(buf.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn camera() -> Intrinsics {
        Intrinsics {
            width: 160,
            height: 100,
            fx: 95.0,
            fy: 95.0,
            cx: 80.0,
            cy: 50.0,
            distortion: vec![0.0; 5],
            frame_id: "c".into(),
        }
    }

    #[test]
    fn a_facing_quad_fills_its_projection() {
        // A 1 m red square 2 m in front of a camera at the origin looking along +z.
        let red = Texture::solid([0, 0, 255]).unwrap();
        let quad = Quad::facing(
            Point3::new(0.0, 0.0, 2.0),
            -Vector3::z(),
            -Vector3::y(),
            1.0,
            1.0,
            red,
        );
        let img = render(&[&quad], &camera(), &Isometry3::identity(), [50, 50, 50]).unwrap();
        let centre = img.at_2d::<core::Vec3b>(50, 80).unwrap();
        assert_eq!(centre[2], 255);
        // 1 m at 2 m with f = 95 is 47.5 px wide: x = 80 ± 23.75.
        assert_eq!(img.at_2d::<core::Vec3b>(50, 80 + 21).unwrap()[2], 255);
        assert_eq!(img.at_2d::<core::Vec3b>(50, 80 + 27).unwrap()[2], 50);
    }

    #[test]
    fn back_faces_and_quads_behind_are_not_drawn() {
        let red = Texture::solid([0, 0, 255]).unwrap();
        let facing_away = Quad::facing(
            Point3::new(0.0, 0.0, 2.0),
            Vector3::z(),
            -Vector3::y(),
            1.0,
            1.0,
            red.clone(),
        );
        let behind = Quad::facing(
            Point3::new(0.0, 0.0, -2.0),
            -Vector3::z(),
            -Vector3::y(),
            1.0,
            1.0,
            red,
        );
        let img = render(
            &[&facing_away, &behind],
            &camera(),
            &Isometry3::identity(),
            [50, 50, 50],
        )
        .unwrap();
        assert_eq!(img.at_2d::<core::Vec3b>(50, 80).unwrap()[2], 50);
    }

    #[test]
    fn near_plane_clipping_keeps_the_floor_in_front() {
        // A floor under a camera looking forward: the floor extends behind the camera too.
        let green = Texture::solid([0, 200, 0]).unwrap();
        let floor = Quad::facing(
            Point3::new(0.0, 1.0, 0.0),
            -Vector3::y(),
            Vector3::z(),
            10.0,
            10.0,
            green,
        );
        let pose = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::identity());
        let img = render(&[&floor], &camera(), &pose, [50, 50, 50]).unwrap();
        // Below the horizon is floor, above is background.
        assert_eq!(img.at_2d::<core::Vec3b>(90, 80).unwrap()[1], 200);
        assert_eq!(img.at_2d::<core::Vec3b>(10, 80).unwrap()[1], 50);
    }

    #[test]
    fn box_has_six_outward_faces() {
        let t = Texture::solid([1, 2, 3]).unwrap();
        let quads = box_quads(
            &Isometry3::identity(),
            Vector3::new(1.0, 2.0, 3.0),
            &[t.clone(), t.clone(), t],
        );
        assert_eq!(quads.len(), 6);
        for q in &quads {
            // The visible side of each face looks outwards: the box centre is behind it.
            let centre_in_quad = q.world_from_quad.inverse() * Point3::origin();
            assert!(centre_in_quad.z > 0.0);
        }
    }
}
