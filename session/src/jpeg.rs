//! The size of a JPEG from its header, read without decoding it: what an image claims before
//! a decoder allocates for it.

/// Width and height, px, of the JPEG in `bytes` from its start-of-frame marker; `None` if the
/// bytes are not a JPEG or end before one.
pub fn jpeg_size(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    let mut i = 2;
    loop {
        // Markers may be padded with fill bytes 0xFF.
        while *bytes.get(i)? == 0xFF && *bytes.get(i + 1)? == 0xFF {
            i += 1;
        }
        if *bytes.get(i)? != 0xFF {
            return None;
        }
        let marker = *bytes.get(i + 1)?;
        i += 2;
        // Markers without a length: TEM, RSTn.
        if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
            continue;
        }
        let len = usize::from(u16::from_be_bytes([*bytes.get(i)?, *bytes.get(i + 1)?]));
        if len < 2 {
            return None;
        }
        // SOF0-3, 5-7, 9-11, 13-15 (not DHT C4, JPG C8, DAC CC).
        let sof = matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if sof {
            let h = u16::from_be_bytes([*bytes.get(i + 3)?, *bytes.get(i + 4)?]);
            let w = u16::from_be_bytes([*bytes.get(i + 5)?, *bytes.get(i + 6)?]);
            return Some((u32::from(w), u32::from(h)));
        }
        // Start of scan before any frame header: not a valid JPEG.
        if marker == 0xDA {
            return None;
        }
        i += len;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal header: SOI, an APP0 segment, SOF0 of `w × h`.
    fn header(w: u16, h: u16) -> Vec<u8> {
        let mut v = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, 0x00, 0x00];
        v.extend([0xFF, 0xC0, 0x00, 0x0B, 0x08]);
        v.extend(h.to_be_bytes());
        v.extend(w.to_be_bytes());
        v.extend([0x01, 0x01, 0x11, 0x00]);
        v
    }

    #[test]
    fn sizes_come_from_the_frame_header_and_junk_is_none() {
        assert_eq!(jpeg_size(&header(640, 400)), Some((640, 400)));
        assert_eq!(jpeg_size(&header(20000, 20000)), Some((20000, 20000)));
        assert_eq!(jpeg_size(b"not a jpeg"), None);
        assert_eq!(jpeg_size(&[0xFF, 0xD8]), None);
        let cut = header(640, 400);
        assert_eq!(jpeg_size(&cut[..cut.len() - 8]), None);
    }
}
