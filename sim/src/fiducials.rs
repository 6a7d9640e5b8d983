//! The rig's fiducials as textured quads: the ChArUco board (OpenCV's own drawing of it) and
//! the fingertip ArUco markers (a black-bordered marker with a one-module white margin).

use mumi_session::{BoardSpec, charuco_board, dictionary};
use nalgebra::Isometry3;
use opencv::aruco::{self, CharucoBoardTrait};
use opencv::core::{self, Mat, Scalar, Size};
use opencv::prelude::*;

use crate::render::{Quad, Texture};
use crate::{Error, Result};

fn cv(what: &'static str) -> impl Fn(opencv::Error) -> Error {
    move |source| Error::OpenCv { what, source }
}

/// Texture resolution of the board, px per m.
const BOARD_PX_PER_M: f64 = 2000.0;

/// The ChArUco board as a texture. OpenCV 4.6 draws it with its object frame's origin at the
/// image's top-left, x along columns and y along rows (no margin here), so the board's object
/// frame *is* the quad's frame: place the quad at `world_from_board`.
pub fn board_quad(spec: &BoardSpec, world_from_board: Isometry3<f64>) -> Result<Quad> {
    let mut board = charuco_board(spec)?;
    let width_m = f64::from(spec.squares_x) * spec.square_m;
    let height_m = f64::from(spec.squares_y) * spec.square_m;
    let size = Size::new(
        (width_m * BOARD_PX_PER_M).round() as i32,
        (height_m * BOARD_PX_PER_M).round() as i32,
    );
    let mut drawn = Mat::default();
    board
        .draw(size, &mut drawn, 0, 1)
        .map_err(cv("draw ChArUco board"))?;
    Ok(Quad {
        world_from_quad: world_from_board,
        width_m,
        height_m,
        texture: Texture::new(drawn)?,
        two_sided: false,
        depth_bias_m: 0.5,
    })
}

/// A fingertip marker's texture and its full side (black square plus white margin), m, for a
/// black square of `marker_m`.
pub fn marker_texture(dictionary_name: &str, id: i32, marker_m: f64) -> Result<(Texture, f64)> {
    let dict = dictionary(dictionary_name)?;
    let bits = dict.marker_size() + 2; // inner bits plus the black border
    let module_px = 12;
    let mut marker = Mat::default();
    aruco::draw_marker(&dict, id, bits * module_px, &mut marker, 1).map_err(cv("draw marker"))?;
    let mut framed = Mat::default();
    core::copy_make_border(
        &marker,
        &mut framed,
        module_px,
        module_px,
        module_px,
        module_px,
        core::BORDER_CONSTANT,
        Scalar::all(255.0),
    )
    .map_err(cv("marker margin"))?;
    let side_m = marker_m * f64::from(bits + 2) / f64::from(bits);
    Ok((Texture::new(framed)?, side_m))
}
