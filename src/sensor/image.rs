//! `sensor_msgs/Image` to a packed RGB buffer, honouring `step` (row padding).

use crate::msgs::{Header, Image};

/// A packed 8-bit RGB image, row-major, no padding.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl RgbImage {
    pub fn new(width: u32, height: u32) -> Self {
        RgbImage { width, height, data: vec![0; width as usize * height as usize * 3] }
    }
    #[inline]
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
    #[inline]
    pub fn set_pixel(&mut self, x: u32, y: u32, rgb: [u8; 3]) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// An `rgb8` Image message of this buffer.
    pub fn to_msg(&self, header: Header) -> Image {
        Image {
            header,
            height: self.height,
            width: self.width,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: self.width * 3,
            data: self.data.clone(),
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ImageError {
    #[error("image encoding '{0}' is not supported (supported: rgb8, bgr8, rgba8, bgra8, mono8)")]
    UnsupportedEncoding(String),
    #[error("image step {step} is less than width {width} x {channels} bytes")]
    StepTooSmall { step: u32, width: u32, channels: u32 },
    #[error("image data has {actual} bytes, but height {height} x step {step} needs {needed}")]
    Truncated { actual: usize, needed: u64, height: u32, step: u32 },
    #[error("image is {width} x {height} pixels: no pixels")]
    Empty { width: u32, height: u32 },
}

/// Decodes rgb8, bgr8, rgba8, bgra8 and mono8 into RGB.
pub fn decode_image(msg: &Image) -> Result<RgbImage, ImageError> {
    // (bytes per pixel, index of r, g, b within a pixel)
    let (channels, order): (u32, [usize; 3]) = match msg.encoding.as_str() {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        "mono8" | "8UC1" => (1, [0, 0, 0]),
        other => return Err(ImageError::UnsupportedEncoding(other.to_string())),
    };
    if msg.width == 0 || msg.height == 0 {
        // Also keeps a 0 x 4e9 image from looping over billions of empty rows.
        return Err(ImageError::Empty { width: msg.width, height: msg.height });
    }
    if (msg.step as u64) < msg.width as u64 * channels as u64 {
        return Err(ImageError::StepTooSmall { step: msg.step, width: msg.width, channels });
    }
    let needed = msg.height as u64 * msg.step as u64;
    if (msg.data.len() as u64) < needed {
        return Err(ImageError::Truncated { actual: msg.data.len(), needed, height: msg.height, step: msg.step });
    }
    let (w, h) = (msg.width as usize, msg.height as usize);
    let mut data = Vec::with_capacity(w * h * 3);
    for row in 0..h {
        let src = &msg.data[row * msg.step as usize..][..w * channels as usize];
        if channels == 3 && order == [0, 1, 2] {
            data.extend_from_slice(src);
            continue;
        }
        for px in src.chunks_exact(channels as usize) {
            data.extend_from_slice(&[px[order[0]], px[order[1]], px[order[2]]]);
        }
    }
    Ok(RgbImage { width: msg.width, height: msg.height, data })
}
