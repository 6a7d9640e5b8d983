//! The simulated room, in the generator's world frame `G` (gravity-aligned, z up, metres):
//! floor and walls, the L-shaped pair of tables of the paper's set-up (§V-A: table A
//! 100×40 cm at 100 cm, table B 80×40 cm at 80 cm), the ChArUco board on the wall above
//! table A, a light switch beside it, and the movable task objects.
//!
//! ```text
//!   y ↑              back wall (x = 2.5)
//!     |   switch ▮ ┌─board─┐
//!     |            ├table A┤        (x 2.05..2.45, y -0.6..0.4)
//!     |  start ●→  │       │
//!     |            └───────┘ table B (x 1.45..2.25, y -1.25..-0.85)
//!     +------------------------→ x
//! ```

use mumi_session::BoardSpec;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use opencv::core::{self, Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;
use rand::Rng;

use crate::fiducials::board_quad;
use crate::render::{Quad, Texture, box_quads};
use crate::{Error, Result};

fn cv(what: &'static str) -> impl Fn(opencv::Error) -> Error {
    move |source| Error::OpenCv { what, source }
}

/// Where the furniture stands, `G`, metres.
pub mod layout {
    /// The back wall's plane, x.
    pub const BACK_WALL_X: f64 = 2.5;
    /// Table A: x range, y range, top height.
    pub const TABLE_A: ([f64; 2], [f64; 2], f64) = ([2.05, 2.45], [-0.6, 0.4], 1.0);
    /// Table B: x range, y range, top height.
    pub const TABLE_B: ([f64; 2], [f64; 2], f64) = ([1.45, 2.25], [-1.25, -0.85], 0.8);
    /// Centre of the board on the back wall (y, z).
    pub const BOARD_CENTRE_YZ: [f64; 2] = [0.2, 1.3];
    /// The light switch plate centre on the back wall (y, z).
    pub const SWITCH_YZ: [f64; 2] = [0.75, 1.25];
    /// Where the operator (or robot) starts, facing +x: (x, y).
    pub const START_XY: [f64; 2] = [0.75, -0.05];
    /// Where one stands to work at table A, facing +x: 0.32 m short of its front edge (x, y).
    pub const STAND_A_XY: [f64; 2] = [TABLE_A.0[0] - 0.32, -0.05];
    /// Where one stands to press the switch, facing the wall (x, y).
    pub const STAND_SWITCH_XY: [f64; 2] = [BACK_WALL_X - 0.5, SWITCH_YZ[0] - 0.2];
    /// The centre of the target mat on table B, where the book and the cup go (x, y).
    pub const MAT_XY: [f64; 2] = [1.88, -1.01];
    /// Side of the target mat, m.
    pub const MAT_M: f64 = 0.16;
}

/// The seed of the room's textures: every session and every trial is in the same room
/// (the paper's one laboratory), only the objects and the people move.
pub const ROOM_SEED: u64 = 0x1AB0_2A70;

/// A movable box: a task object.
#[derive(Debug, Clone)]
pub struct Object {
    /// Name, e.g. `tea_bag`.
    pub name: String,
    /// `G ← object`: the box centre, m.
    pub world_from_object: Isometry3<f64>,
    /// Box size along its x, y, z, m.
    pub size_m: Vector3<f64>,
    /// Face textures: top/bottom, ±x faces, ±y faces.
    pub faces: [Texture; 3],
}

impl Object {
    /// The box's faces at a pose.
    pub fn quads_at(&self, world_from_object: &Isometry3<f64>) -> Vec<Quad> {
        box_quads(world_from_object, self.size_m, &self.faces)
            .into_iter()
            .map(|q| q.with_depth_bias(0.1))
            .collect()
    }
}

/// The static scene and the task objects at their initial poses.
#[derive(Debug, Clone)]
pub struct World {
    /// Room, furniture, board: what never moves.
    pub static_quads: Vec<Quad>,
    /// Task objects.
    pub objects: Vec<Object>,
    /// `T^G_{tag}`: the board's OpenCV object frame in `G`; `None` when the scene has no board.
    pub world_from_board: Option<Isometry3<f64>>,
    /// Background (ceiling) colour, BGR.
    pub background: [u8; 3],
}

impl World {
    /// The object of a name.
    pub fn object(&self, name: &str) -> Option<&Object> {
        self.objects.iter().find(|o| o.name == name)
    }
}

/// A blotchy texture: smoothed noise around a base colour, deterministic in `rng`.
pub fn noise_texture(
    rng: &mut impl Rng,
    size_px: i32,
    blob_px: i32,
    base_bgr: [f64; 3],
    contrast: f64,
) -> Result<Texture> {
    let small = (size_px / blob_px.max(1)).max(2);
    let values: Vec<u8> = (0..small * small).map(|_| rng.random::<u8>()).collect();
    let noise = Mat::from_slice(&values)
        .map_err(cv("noise"))?
        .reshape(1, small)
        .map_err(cv("noise"))?
        .try_clone()
        .map_err(cv("noise"))?;
    let mut big = Mat::default();
    imgproc::resize(
        &noise,
        &mut big,
        Size::new(size_px, size_px),
        0.0,
        0.0,
        imgproc::INTER_CUBIC,
    )
    .map_err(cv("resize"))?;
    let mut smooth = Mat::default();
    let k = (blob_px | 1).max(3);
    imgproc::gaussian_blur_def(&big, &mut smooth, Size::new(k, k), 0.0).map_err(cv("blur"))?;
    let mut channels = core::Vector::<Mat>::new();
    for c in base_bgr {
        let mut ch = Mat::default();
        // value = base * (1 - contrast/2 + contrast * noise/255)
        smooth
            .convert_to(
                &mut ch,
                core::CV_8U,
                c * contrast / 255.0,
                c * (1.0 - contrast / 2.0),
            )
            .map_err(cv("colour"))?;
        channels.push(ch);
    }
    let mut bgr = Mat::default();
    core::merge(&channels, &mut bgr).map_err(cv("merge"))?;
    Texture::new(bgr)
}

fn quad_facing(
    centre: [f64; 3],
    normal: [f64; 3],
    up: [f64; 3],
    w: f64,
    h: f64,
    t: &Texture,
) -> Quad {
    Quad::facing(
        Point3::from(centre),
        Vector3::from(normal),
        Vector3::from(up),
        w,
        h,
        t.clone(),
    )
}

fn table_quads(x: [f64; 2], y: [f64; 2], top_m: f64, wood: &Texture, leg: &Texture) -> Vec<Quad> {
    let slab = 0.04;
    let centre =
        Isometry3::translation((x[0] + x[1]) / 2.0, (y[0] + y[1]) / 2.0, top_m - slab / 2.0);
    let mut quads = box_quads(
        &centre,
        Vector3::new(x[1] - x[0], y[1] - y[0], slab),
        &[wood.clone(), wood.clone(), wood.clone()],
    );
    // A skirt under the top hides the void: one box from the floor to the slab, inset.
    let inset = 0.05;
    let body = Isometry3::translation(
        (x[0] + x[1]) / 2.0,
        (y[0] + y[1]) / 2.0,
        (top_m - slab) / 2.0,
    );
    quads.extend(box_quads(
        &body,
        Vector3::new(
            x[1] - x[0] - 2.0 * inset,
            y[1] - y[0] - 2.0 * inset,
            top_m - slab,
        ),
        &[leg.clone(), leg.clone(), leg.clone()],
    ));
    quads
}

/// Builds the room for a task's objects. `board` is `None` for a scene without the board
/// (the `no-board` fault). The room is the same every time ([`ROOM_SEED`]).
pub fn build(board: Option<&BoardSpec>, objects: Vec<Object>) -> Result<World> {
    use layout::*;
    use rand::SeedableRng;
    let rng = &mut rand_chacha::ChaCha8Rng::seed_from_u64(ROOM_SEED);
    let floor = noise_texture(rng, 1024, 24, [95.0, 110.0, 125.0], 0.7)?;
    let wall = noise_texture(rng, 512, 40, [200.0, 205.0, 210.0], 0.35)?;
    let side_wall = noise_texture(rng, 512, 40, [170.0, 190.0, 200.0], 0.35)?;
    let wood = noise_texture(rng, 256, 12, [70.0, 120.0, 170.0], 0.45)?;
    let wood_b = noise_texture(rng, 256, 12, [90.0, 140.0, 120.0], 0.45)?;
    let leg = noise_texture(rng, 128, 16, [60.0, 70.0, 80.0], 0.4)?;
    let switch_plate = Texture::solid([235, 235, 235])?;
    let switch_key = Texture::solid([40, 40, 200])?;

    let back = BACK_WALL_X;
    let mut quads = vec![
        // Floor (seen from above) and walls (seen from inside).
        quad_facing(
            [0.5, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            5.0,
            4.0,
            &floor,
        ),
        quad_facing(
            [back, 0.0, 1.25],
            [-1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            4.0,
            2.5,
            &wall,
        ),
        quad_facing(
            [0.5, 2.0, 1.25],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            4.0,
            2.5,
            &side_wall,
        ),
        quad_facing(
            [0.5, -2.0, 1.25],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            4.0,
            2.5,
            &side_wall,
        ),
        quad_facing(
            [-1.5, 0.0, 1.25],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            4.0,
            2.5,
            &wall,
        ),
        // The light switch: a plate and its key, just proud of the wall.
        quad_facing(
            [back - 0.004, SWITCH_YZ[0], SWITCH_YZ[1]],
            [-1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            0.08,
            0.12,
            &switch_plate,
        )
        .with_depth_bias(0.5),
        quad_facing(
            [back - 0.008, SWITCH_YZ[0], SWITCH_YZ[1]],
            [-1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            0.025,
            0.05,
            &switch_key,
        )
        .with_depth_bias(0.6),
    ];
    quads.extend(table_quads(TABLE_A.0, TABLE_A.1, TABLE_A.2, &wood, &leg));
    quads.extend(table_quads(TABLE_B.0, TABLE_B.1, TABLE_B.2, &wood_b, &leg));
    // The target mat on table B, just above its top.
    quads.push(
        quad_facing(
            [MAT_XY[0], MAT_XY[1], TABLE_B.2 + 0.001],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            MAT_M,
            MAT_M,
            &Texture::solid([70, 190, 90])?,
        )
        .with_depth_bias(0.05),
    );

    let world_from_board = match board {
        None => None,
        Some(spec) => {
            let w = f64::from(spec.squares_x) * spec.square_m;
            let h = f64::from(spec.squares_y) * spec.square_m;
            // Landscape on the wall: the board's x axis (squares_x) runs down the wall, its y
            // axis (squares_y) along +y, so its z points into the wall and its face along -x.
            let [cy, cz] = BOARD_CENTRE_YZ;
            let rot = nalgebra::Rotation3::from_basis_unchecked(&[
                -Vector3::z(),
                Vector3::y(),
                Vector3::x(),
            ]);
            let origin = Point3::new(back - 0.002, cy - h / 2.0, cz + w / 2.0);
            let pose = Isometry3::from_parts(
                Translation3::from(origin.coords),
                UnitQuaternion::from_rotation_matrix(&rot),
            );
            quads.push(board_quad(spec, pose)?);
            Some(pose)
        }
    };
    Ok(World {
        static_quads: quads,
        objects,
        world_from_board,
        background: [215, 215, 215],
    })
}

/// A movable box of one colour with slightly darker sides.
pub fn object(
    name: &str,
    centre: [f64; 3],
    yaw_rad: f64,
    size_m: [f64; 3],
    bgr: [u8; 3],
) -> Result<Object> {
    let shade = |f: f64| {
        [
            (f64::from(bgr[0]) * f) as u8,
            (f64::from(bgr[1]) * f) as u8,
            (f64::from(bgr[2]) * f) as u8,
        ]
    };
    Ok(Object {
        name: name.into(),
        world_from_object: Isometry3::from_parts(
            Translation3::new(centre[0], centre[1], centre[2]),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
        ),
        size_m: Vector3::from(size_m),
        faces: [
            Texture::solid(bgr)?,
            Texture::solid(shade(0.8))?,
            Texture::solid(shade(0.65))?,
        ],
    })
}
