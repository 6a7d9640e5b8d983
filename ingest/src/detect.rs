//! Fiducial detection with OpenCV 4.6's aruco module: the ChArUco board's pose in a camera
//! image (interpolated corners, PnP with the camera's intrinsics and distortion), and the two
//! fingertip markers of the hand gripper.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use opencv::aruco::{self, CharucoBoard, DetectorParameters, DetectorParametersTrait, Dictionary};
use opencv::core::{self, Mat, Point2f, Point3f, Ptr, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use mumi_session::{Intrinsics, SessionMeta, charuco_board, dictionary};

use crate::{Error, Result};

/// Detection settings. A rig TOML sets them under `[detect]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectConfig {
    /// Fewest interpolated ChArUco corners for a board pose. Default 6.
    pub min_board_corners: usize,
    /// Largest reprojection RMS of a board pose, px; worse poses are dropped. Default 2.0.
    pub max_reprojection_px: f64,
    /// OpenCV's `minMarkerDistanceRate`. Default 0.03 (OpenCV's 0.05 merges a marker printed
    /// with a thin white margin on a darker surface with its margin's outline, and loses it).
    pub min_marker_distance_rate: f64,
    /// Board detections per node the anchor should average: when the frames the 10 Hz output
    /// uses give fewer, the board is looked for in the other frames too. Default 100.
    pub anchor_samples_min: usize,
    /// Largest image decoded, pixels (width × height as its JPEG header says): a larger
    /// image, or one of another size than its camera_info, is a bad image and never
    /// decoded. Default 16 777 216 (4096²).
    pub max_image_pixels: u64,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            min_board_corners: 6,
            max_reprojection_px: 2.0,
            min_marker_distance_rate: 0.03,
            anchor_samples_min: 100,
            max_image_pixels: 4096 * 4096,
        }
    }
}

/// The board seen in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardObservation {
    /// `T^{C}_{tag}`: the board (OpenCV's ChArUco object frame) in the camera optical frame, m.
    pub camera_from_board: Isometry3<f64>,
    /// Interpolated ChArUco corners used.
    pub corners: usize,
    /// Reprojection RMS of those corners, px.
    pub reprojection_rms_px: f64,
}

/// The two fingertip markers seen in one hand image.
#[derive(Debug, Clone, PartialEq)]
pub struct FingerObservation {
    /// Marker centres in the camera optical frame, m, in the order of the metadata's ids.
    pub tips_in_camera: [Vector3<f64>; 2],
    /// Distance between the two marker centres, m.
    pub distance_m: f64,
}

/// What one image shows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Detection {
    /// ArUco markers decoded (board and fingertips).
    pub markers: usize,
    /// The board's pose, when enough corners were found.
    pub board: Option<BoardObservation>,
    /// The fingertips, when both markers were found (hand images only).
    pub fingers: Option<FingerObservation>,
}

/// A detector for one session's board and fingertip markers. Holds OpenCV objects, so make
/// one per thread.
pub struct Detector {
    dictionary: Ptr<Dictionary>,
    board: Ptr<CharucoBoard>,
    params: Ptr<DetectorParameters>,
    finger_ids: [i32; 2],
    finger_marker_m: f64,
    cfg: DetectConfig,
}

fn cv(what: &'static str) -> impl Fn(opencv::Error) -> Error {
    move |source| Error::OpenCv { what, source }
}

/// The camera matrix and distortion of intrinsics, as OpenCV wants them.
pub fn camera_matrices(k: &Intrinsics) -> Result<(Mat, Mat)> {
    let camera = Mat::from_slice_2d(&[[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])
        .map_err(cv("camera matrix"))?;
    let dist = Mat::from_slice(&k.distortion)
        .map_err(cv("distortion"))?
        .try_clone()
        .map_err(cv("distortion"))?;
    Ok((camera, dist))
}

/// An isometry from OpenCV's Rodrigues rotation vector and translation.
pub fn isometry_from_rvec_tvec(rvec: [f64; 3], tvec: [f64; 3]) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::from(rvec));
    Isometry3::from_parts(Translation3::new(tvec[0], tvec[1], tvec[2]), rotation)
}

fn vec3(m: &Mat) -> Result<[f64; 3]> {
    let v = m.data_typed::<f64>().map_err(cv("pose vector"))?;
    match v {
        [a, b, c] => Ok([*a, *b, *c]),
        _ => Err(Error::OpenCv {
            what: "pose vector",
            source: opencv::Error::new(core::StsBadSize, "expected 3 values"),
        }),
    }
}

impl Detector {
    /// A detector for the board and fingertip markers a session's metadata describes.
    pub fn new(meta: &SessionMeta, cfg: &DetectConfig) -> Result<Self> {
        let dictionary = dictionary(&meta.board.dictionary)?;
        let board = charuco_board(&meta.board)?;
        let mut params = DetectorParameters::create().map_err(cv("detector parameters"))?;
        params.set_min_marker_distance_rate(cfg.min_marker_distance_rate);
        Ok(Self {
            dictionary,
            board,
            params,
            finger_ids: meta.finger_marker_ids,
            finger_marker_m: meta.finger_marker_m,
            cfg: cfg.clone(),
        })
    }

    /// Decodes a JPEG (to grey) and detects in it. An image whose header gives another size
    /// than `intrinsics`, or more pixels than the config allows, is refused undecoded.
    pub fn detect_jpeg(
        &self,
        jpeg: &[u8],
        intrinsics: &Intrinsics,
        fingers: bool,
    ) -> Result<Detection> {
        let Some((w, h)) = mumi_session::jpeg_size(jpeg) else {
            return Err(Error::BadImage {
                reason: format!("{} bytes without a JPEG frame header", jpeg.len()),
            });
        };
        if u64::from(w) * u64::from(h) > self.cfg.max_image_pixels {
            return Err(Error::BadImage {
                reason: format!(
                    "{w}×{h} px is over the {} px limit ([detect] max_image_pixels)",
                    self.cfg.max_image_pixels
                ),
            });
        }
        if (w, h) != (intrinsics.width, intrinsics.height) {
            return Err(Error::BadImage {
                reason: format!(
                    "{w}×{h} px, but its camera_info says {}×{}",
                    intrinsics.width, intrinsics.height
                ),
            });
        }
        let gray = decode_gray(jpeg)?;
        self.detect(&gray, intrinsics, fingers)
    }

    /// Detects the board (and, if `fingers`, the fingertip markers) in a grey image.
    pub fn detect(&self, gray: &Mat, intrinsics: &Intrinsics, fingers: bool) -> Result<Detection> {
        let mut corners: Vector<Vector<Point2f>> = Vector::new();
        let mut ids: Vector<i32> = Vector::new();
        let mut rejected: Vector<Vector<Point2f>> = Vector::new();
        aruco::detect_markers(
            gray,
            &self.dictionary,
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )
        .map_err(cv("detect_markers"))?;
        let mut detection = Detection {
            markers: ids.len(),
            ..Default::default()
        };
        if ids.is_empty() {
            return Ok(detection);
        }
        let (camera, dist) = camera_matrices(intrinsics)?;

        // Fingertip markers are not board markers: pull them out first.
        let mut board_corners: Vector<Vector<Point2f>> = Vector::new();
        let mut board_ids: Vector<i32> = Vector::new();
        let mut tip_corners: [Option<Vector<Point2f>>; 2] = [None, None];
        for (id, c) in ids.iter().zip(corners.iter()) {
            if let Some(slot) = self.finger_ids.iter().position(|&f| f == id) {
                tip_corners[slot] = Some(c);
            } else {
                board_ids.push(id);
                board_corners.push(c);
            }
        }
        if fingers && let [Some(a), Some(b)] = &tip_corners {
            detection.fingers = self.fingers(a, b, &camera, &dist)?;
        }
        if !board_ids.is_empty() {
            detection.board = self.board_pose(gray, &board_corners, &board_ids, &camera, &dist)?;
        }
        Ok(detection)
    }

    fn fingers(
        &self,
        a: &Vector<Point2f>,
        b: &Vector<Point2f>,
        camera: &Mat,
        dist: &Mat,
    ) -> Result<Option<FingerObservation>> {
        let mut quads: Vector<Vector<Point2f>> = Vector::new();
        quads.push(a.clone());
        quads.push(b.clone());
        let mut rvecs: Vector<core::Vec3d> = Vector::new();
        let mut tvecs: Vector<core::Vec3d> = Vector::new();
        aruco::estimate_pose_single_markers_def(
            &quads,
            self.finger_marker_m as f32,
            camera,
            dist,
            &mut rvecs,
            &mut tvecs,
        )
        .map_err(cv("estimate_pose_single_markers"))?;
        if tvecs.len() != 2 {
            return Ok(None);
        }
        let t = |i: usize| -> Result<Vector3<f64>> {
            let v = tvecs.get(i).map_err(cv("marker pose"))?;
            Ok(Vector3::new(v[0], v[1], v[2]))
        };
        let tips = [t(0)?, t(1)?];
        let distance_m = (tips[0] - tips[1]).norm();
        Ok(distance_m.is_finite().then_some(FingerObservation {
            tips_in_camera: tips,
            distance_m,
        }))
    }

    fn board_pose(
        &self,
        gray: &Mat,
        corners: &Vector<Vector<Point2f>>,
        ids: &Vector<i32>,
        camera: &Mat,
        dist: &Mat,
    ) -> Result<Option<BoardObservation>> {
        let mut charuco_corners: Vector<Point2f> = Vector::new();
        let mut charuco_ids: Vector<i32> = Vector::new();
        let n = aruco::interpolate_corners_charuco(
            corners,
            ids,
            gray,
            &self.board,
            &mut charuco_corners,
            &mut charuco_ids,
            camera,
            dist,
            2,
        )
        .map_err(cv("interpolate_corners_charuco"))?;
        if (n.max(0) as usize) < self.cfg.min_board_corners {
            return Ok(None);
        }
        let mut rvec = Mat::default();
        let mut tvec = Mat::default();
        let ok = aruco::estimate_pose_charuco_board(
            &charuco_corners,
            &charuco_ids,
            &self.board,
            camera,
            dist,
            &mut rvec,
            &mut tvec,
            false,
        )
        .map_err(cv("estimate_pose_charuco_board"))?;
        if !ok {
            return Ok(None);
        }
        let (r, t) = (vec3(&rvec)?, vec3(&tvec)?);
        let camera_from_board = isometry_from_rvec_tvec(r, t);
        // Reprojection RMS of the corners used.
        let all = self.board.chessboard_corners();
        let mut object: Vector<Point3f> = Vector::new();
        for id in charuco_ids.iter() {
            object.push(
                all.get(id.max(0) as usize)
                    .map_err(cv("chessboard corner"))?,
            );
        }
        let mut projected: Vector<Point2f> = Vector::new();
        opencv::calib3d::project_points_def(&object, &rvec, &tvec, camera, dist, &mut projected)
            .map_err(cv("project_points"))?;
        let sq: f64 = projected
            .iter()
            .zip(charuco_corners.iter())
            .map(|(p, q)| f64::from((p.x - q.x).powi(2) + (p.y - q.y).powi(2)))
            .sum();
        let rms = (sq / charuco_corners.len().max(1) as f64).sqrt();
        let usable = rms.is_finite()
            && rms <= self.cfg.max_reprojection_px
            && camera_from_board.translation.vector.z > 0.0;
        if !usable {
            return Ok(None);
        }
        Ok(Some(BoardObservation {
            camera_from_board,
            corners: charuco_corners.len(),
            reprojection_rms_px: rms,
        }))
    }
}

/// Decodes a JPEG straight to an 8-bit grey image.
pub fn decode_gray(jpeg: &[u8]) -> Result<Mat> {
    let buf = Mat::from_slice(jpeg).map_err(cv("jpeg buffer"))?;
    let img = opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_GRAYSCALE)
        .map_err(cv("imdecode"))?;
    if img.empty() {
        return Err(Error::BadImage {
            reason: format!("{} bytes do not decode as an image", jpeg.len()),
        });
    }
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::imgproc;

    fn fixture_meta() -> SessionMeta {
        // The fixtures' record (fixtures/README.md).
        let record = [
            ("task", "tea_bag_placement"),
            ("board_dictionary", "DICT_4X4_50"),
            ("board_squares_x", "5"),
            ("board_squares_y", "7"),
            ("board_square_m", "0.1"),
            ("board_marker_m", "0.075"),
            ("finger_marker_ids", "40,41"),
            ("finger_marker_m", "0.016"),
            ("gripper_open_m", "0.1"),
            ("gripper_closed_m", "0.03"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect();
        SessionMeta::from_record(&record, std::path::Path::new("test")).unwrap()
    }

    /// OpenCV aruco smoke test: draw a ChArUco board, view it through a known homography,
    /// detect it and recover the pose.
    #[test]
    fn detects_a_drawn_board_at_a_known_pose() {
        let meta = fixture_meta();
        let mut board = charuco_board(&meta.board).unwrap();
        let px_per_m = 1000.0;
        let (w, h) = ((0.5 * px_per_m) as i32, (0.7 * px_per_m) as i32);
        let mut drawn = Mat::default();
        board.draw(core::Size::new(w, h), &mut drawn, 0, 1).unwrap();
        // Board 1.2 m in front of a 640x400 camera, fronto-parallel, its origin up-left.
        let k = Intrinsics {
            width: 640,
            height: 400,
            fx: 380.0,
            fy: 380.0,
            cx: 320.0,
            cy: 200.0,
            distortion: vec![0.0; 5],
            frame_id: "c".into(),
        };
        let (tx, ty, tz) = (-0.25, -0.35, 1.2);
        // pixel = K (X/s·[1 0 0]ᵀ + Y/s·[0 1 0]ᵀ + t) for a texture pixel (X, Y).
        let s = 1.0 / px_per_m;
        let hmat = Mat::from_slice_2d(&[
            [k.fx * s, 0.0, k.fx * tx + k.cx * tz],
            [0.0, k.fy * s, k.fy * ty + k.cy * tz],
            [0.0, 0.0, tz],
        ])
        .unwrap();
        let mut view =
            Mat::new_rows_cols_with_default(400, 640, core::CV_8UC1, core::Scalar::all(110.0))
                .unwrap();
        imgproc::warp_perspective(
            &drawn,
            &mut view,
            &hmat,
            core::Size::new(640, 400),
            imgproc::INTER_LINEAR,
            core::BORDER_TRANSPARENT,
            core::Scalar::all(0.0),
        )
        .unwrap();
        let det = Detector::new(&meta, &DetectConfig::default()).unwrap();
        let found = det.detect(&view, &k, false).unwrap();
        assert!(found.markers >= 15, "{} markers", found.markers);
        let b = found.board.expect("board pose");
        assert_eq!(b.corners, 24);
        let t = b.camera_from_board.translation.vector;
        assert!((t - Vector3::new(tx, ty, tz)).norm() < 0.005, "{t:?}");
        assert!(b.camera_from_board.rotation.angle() < 0.01);
        assert!(b.reprojection_rms_px < 0.5);
    }

    #[test]
    fn a_bad_jpeg_is_an_error() {
        assert!(matches!(
            decode_gray(b"not a jpeg"),
            Err(Error::BadImage { .. })
        ));
    }

    /// An image of another size than its camera_info, or over the pixel limit, is refused
    /// from its header, before anything is decoded.
    #[test]
    fn images_are_checked_against_camera_info_and_the_pixel_limit() {
        let meta = fixture_meta();
        let img = Mat::new_rows_cols_with_default(48, 64, core::CV_8UC1, core::Scalar::all(90.0))
            .unwrap();
        let mut jpeg = Vector::<u8>::new();
        opencv::imgcodecs::imencode(".jpg", &img, &mut jpeg, &Vector::new()).unwrap();
        let jpeg = jpeg.to_vec();
        let k = |width, height| Intrinsics {
            width,
            height,
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
            distortion: vec![0.0; 5],
            frame_id: "c".into(),
        };
        let det = Detector::new(&meta, &DetectConfig::default()).unwrap();
        assert!(det.detect_jpeg(&jpeg, &k(64, 48), false).is_ok());
        let e = det
            .detect_jpeg(&jpeg, &k(100000, 48), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("64×48") && e.contains("camera_info"), "{e}");
        let small = DetectConfig {
            max_image_pixels: 1000,
            ..DetectConfig::default()
        };
        let det = Detector::new(&meta, &small).unwrap();
        let e = det
            .detect_jpeg(&jpeg, &k(64, 48), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("max_image_pixels"), "{e}");
        let e = det
            .detect_jpeg(b"junk", &k(64, 48), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("JPEG"), "{e}");
    }
}
