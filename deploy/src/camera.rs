//! The robot's cameras: the body (chest) and wrist (hand) cameras read with OpenCV's video
//! capture (a V4L2 device index, a device path, a GStreamer/URL source, or a video file or
//! image sequence such as `frames/chest_%04d.jpg`), each frame re-encoded as the JPEG the
//! policy was trained on.

use std::time::Instant;

use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use opencv::videoio::{CAP_ANY, VideoCapture};

use crate::error::Error;

/// Both cameras.
pub struct Cameras {
    chest: (String, VideoCapture),
    hand: (String, VideoCapture),
    jpeg_quality: i32,
}

fn open(source: &str) -> Result<VideoCapture, Error> {
    let bad = |reason: String| Error::Camera {
        source_name: source.into(),
        reason,
    };
    let cap = match source.parse::<i32>() {
        Ok(index) => VideoCapture::new(index, CAP_ANY),
        Err(_) => VideoCapture::from_file(source, CAP_ANY),
    }
    .map_err(|e| bad(e.to_string()))?;
    if !cap.is_opened().map_err(|e| bad(e.to_string()))? {
        return Err(bad("does not open".into()));
    }
    Ok(cap)
}

impl Cameras {
    /// Opens the chest and hand camera sources; frames are encoded at `jpeg_quality`.
    pub fn open(chest: &str, hand: &str, jpeg_quality: i32) -> Result<Self, Error> {
        Ok(Self {
            chest: (chest.into(), open(chest)?),
            hand: (hand.into(), open(hand)?),
            jpeg_quality,
        })
    }

    fn grab(cam: &mut (String, VideoCapture), quality: i32) -> Result<Vec<u8>, Error> {
        let bad = |reason: String| Error::Camera {
            source_name: cam.0.clone(),
            reason,
        };
        let mut frame = Mat::default();
        let got = cam.1.read(&mut frame).map_err(|e| bad(e.to_string()))?;
        if !got || frame.empty() {
            return Err(bad("gave no frame".into()));
        }
        let mut jpeg = Vector::<u8>::new();
        let params = Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
        opencv::imgcodecs::imencode(".jpg", &frame, &mut jpeg, &params)
            .map_err(|e| bad(e.to_string()))?;
        Ok(jpeg.to_vec())
    }

    /// One frame of each camera as JPEG, and the time reading both took, s.
    pub fn read(&mut self) -> Result<([Vec<u8>; 2], f64), Error> {
        let t = Instant::now();
        let chest = Self::grab(&mut self.chest, self.jpeg_quality)?;
        let hand = Self::grab(&mut self.hand, self.jpeg_quality)?;
        Ok(([chest, hand], t.elapsed().as_secs_f64()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_image_sequences_and_names_bad_sources() {
        let dir = tempfile::tempdir().unwrap();
        for i in 0..3 {
            let img = Mat::new_rows_cols_with_default(
                40,
                64,
                opencv::core::CV_8UC3,
                opencv::core::Scalar::all(40.0 * i as f64),
            )
            .unwrap();
            for cam in ["chest", "hand"] {
                let p = dir.path().join(format!("{cam}_{i:04}.jpg"));
                opencv::imgcodecs::imwrite(p.to_str().unwrap(), &img, &Vector::new()).unwrap();
            }
        }
        let src = |cam: &str| {
            dir.path()
                .join(format!("{cam}_%04d.jpg"))
                .display()
                .to_string()
        };
        let mut cams = Cameras::open(&src("chest"), &src("hand"), 90).unwrap();
        let ([c, h], _) = cams.read().unwrap();
        assert!(c.starts_with(&[0xFF, 0xD8]) && h.starts_with(&[0xFF, 0xD8]));
        cams.read().unwrap();
        cams.read().unwrap();
        let e = cams.read().unwrap_err().to_string();
        assert!(
            e.contains("chest_%04d.jpg") && e.contains("no frame"),
            "{e}"
        );
        let e = Cameras::open("/nonexistent/video.mp4", &src("hand"), 90)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/nonexistent/video.mp4"), "{e}");
    }
}
