//! The calibration board a session names, as OpenCV's ChArUco board: what the simulator
//! draws and what ingest detects, from one definition.

use opencv::aruco::{self, CharucoBoard, Dictionary};
use opencv::core::Ptr;

use crate::meta::BoardSpec;
use crate::{Error, Result};

fn cv(what: &'static str) -> impl Fn(opencv::Error) -> Error {
    move |source| Error::OpenCv { what, source }
}

/// The OpenCV predefined dictionary of a name such as `DICT_4X4_50`.
pub fn dictionary(name: &str) -> Result<Ptr<Dictionary>> {
    use aruco::PREDEFINED_DICTIONARY_NAME as D;
    let id = match name {
        "DICT_4X4_50" => D::DICT_4X4_50,
        "DICT_4X4_100" => D::DICT_4X4_100,
        "DICT_4X4_250" => D::DICT_4X4_250,
        "DICT_4X4_1000" => D::DICT_4X4_1000,
        "DICT_5X5_50" => D::DICT_5X5_50,
        "DICT_5X5_100" => D::DICT_5X5_100,
        "DICT_5X5_250" => D::DICT_5X5_250,
        "DICT_5X5_1000" => D::DICT_5X5_1000,
        "DICT_6X6_50" => D::DICT_6X6_50,
        "DICT_6X6_100" => D::DICT_6X6_100,
        "DICT_6X6_250" => D::DICT_6X6_250,
        "DICT_6X6_1000" => D::DICT_6X6_1000,
        "DICT_7X7_50" => D::DICT_7X7_50,
        "DICT_7X7_100" => D::DICT_7X7_100,
        "DICT_7X7_250" => D::DICT_7X7_250,
        "DICT_7X7_1000" => D::DICT_7X7_1000,
        "DICT_ARUCO_ORIGINAL" => D::DICT_ARUCO_ORIGINAL,
        _ => return Err(Error::UnknownDictionary { name: name.into() }),
    };
    aruco::get_predefined_dictionary(id).map_err(cv("aruco dictionary"))
}

/// The OpenCV ChArUco board of a spec.
pub fn charuco_board(spec: &BoardSpec) -> Result<Ptr<CharucoBoard>> {
    let dict = dictionary(&spec.dictionary)?;
    CharucoBoard::create(
        spec.squares_x as i32,
        spec.squares_y as i32,
        spec.square_m as f32,
        spec.marker_m as f32,
        &dict,
    )
    .map_err(cv("ChArUco board"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_an_unknown_dictionary() {
        assert!(dictionary("DICT_4X4_50").is_ok());
        let err = dictionary("DICT_9X9_1").unwrap_err();
        assert!(matches!(err, Error::UnknownDictionary { .. }));
        assert!(err.to_string().contains("DICT_9X9_1"), "{err}");
    }
}
