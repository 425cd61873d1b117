//! `sensor_msgs/Image` (honouring `step`, the row padding) and `sensor_msgs/CompressedImage`
//! (JPEG or PNG, as image_transport's `compressed` plugin publishes) to a packed RGB buffer.

use crate::msgs::{CompressedImage, Header, Image};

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

    /// A JPEG CompressedImage message of this buffer, as image_transport's compressed plugin
    /// sends an rgb8 image (format `rgb8; jpeg compressed bgr8`, quality [`JPEG_QUALITY`]).
    pub fn to_jpeg_msg(&self, header: Header) -> Result<CompressedImage, ImageError> {
        let mut data = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, JPEG_QUALITY)
            .encode(&self.data, self.width, self.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| ImageError::Unencodable { width: self.width, height: self.height, reason: e.to_string() })?;
        Ok(CompressedImage { header, format: "rgb8; jpeg compressed bgr8".into(), data })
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
    #[error("compressed image format '{0}' is not supported (supported: jpeg and png, as image_transport's compressed plugin sends them)")]
    UnsupportedFormat(String),
    #[error("compressed image ({format}) does not decode: {reason}")]
    Undecodable { format: String, reason: String },
    #[error("compressed image is {width} x {height} pixels, the camera's (CameraInfo) {camera_width} x {camera_height}")]
    SizeMismatch { width: u32, height: u32, camera_width: u32, camera_height: u32 },
    #[error("a {width} x {height} image does not encode as JPEG: {reason}")]
    Unencodable { width: u32, height: u32, reason: String },
}

/// JPEG quality of image_transport's compressed plugin by default.
pub const JPEG_QUALITY: u8 = 95;

/// A camera frame as it arrived: raw, or compressed (image_transport's `compressed`), which is
/// decoded only when a scan uses it.
#[derive(Debug, Clone)]
pub enum CameraFrame {
    Raw(Image),
    Compressed(CompressedImage),
}

impl CameraFrame {
    pub fn header(&self) -> &Header {
        match self {
            CameraFrame::Raw(m) => &m.header,
            CameraFrame::Compressed(m) => &m.header,
        }
    }

    /// The frame in RGB. `camera_size` (CameraInfo's width and height): a compressed image
    /// of another size is refused before it is decoded (a raw one is checked where it is
    /// used, by the colouriser).
    pub fn decode(&self, camera_size: (u32, u32)) -> Result<RgbImage, ImageError> {
        match self {
            CameraFrame::Raw(m) => decode_image(m),
            CameraFrame::Compressed(m) => decode_compressed(m, Some(camera_size)),
        }
    }
}

/// Largest compressed image decoded, per side (pixels), and its decoding's memory: a crafted
/// header cannot make it allocate more.
const MAX_COMPRESSED_SIDE: u32 = 16_384;
const MAX_COMPRESSED_ALLOC: u64 = 256 << 20;

/// Decodes a JPEG or PNG `sensor_msgs/CompressedImage` into RGB. The format field is
/// image_transport's: `jpeg` or `png`, or `ENCODING; jpeg compressed ENCODING` (the colours
/// are stored as RGB either way); empty, the data's own signature tells. Depth images
/// (`compressedDepth`) are refused, so is an image whose header gives another size than
/// `expected_size` (checked before decoding), and a JPEG cut short (its decoder would fill
/// the missing part with grey).
pub fn decode_compressed(msg: &CompressedImage, expected_size: Option<(u32, u32)>) -> Result<RgbImage, ImageError> {
    use image::ImageDecoder;
    let format = msg.format.to_ascii_lowercase();
    let codec = if format.contains("compresseddepth") {
        return Err(ImageError::UnsupportedFormat(msg.format.clone()));
    } else if format.contains("jpeg") || format.contains("jpg") {
        image::ImageFormat::Jpeg
    } else if format.contains("png") {
        image::ImageFormat::Png
    } else if format.trim().is_empty() {
        match image::guess_format(&msg.data) {
            Ok(f @ (image::ImageFormat::Jpeg | image::ImageFormat::Png)) => f,
            _ => return Err(ImageError::UnsupportedFormat(msg.format.clone())),
        }
    } else {
        return Err(ImageError::UnsupportedFormat(msg.format.clone()));
    };
    let undecodable = |reason: String| ImageError::Undecodable { format: msg.format.clone(), reason };
    // A JPEG ends with its EOI marker (OpenCV, and so image_transport, always write it);
    // trailing zero bytes are padding.
    if codec == image::ImageFormat::Jpeg && !msg.data.iter().rposition(|&b| b != 0).is_some_and(|end| end >= 1 && msg.data[end - 1..=end] == [0xFF, 0xD9]) {
        return Err(undecodable(format!("no end-of-image marker: cut short ({} bytes)", msg.data.len())));
    }
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(&msg.data), codec);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_COMPRESSED_SIDE);
    limits.max_image_height = Some(MAX_COMPRESSED_SIDE);
    limits.max_alloc = Some(MAX_COMPRESSED_ALLOC);
    reader.limits(limits.clone());
    let decoder = reader.into_decoder().map_err(|e| undecodable(e.to_string()))?;
    let (width, height) = decoder.dimensions();
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { width, height });
    }
    if let Some((camera_width, camera_height)) = expected_size.filter(|&size| size != (width, height)) {
        return Err(ImageError::SizeMismatch { width, height, camera_width, camera_height });
    }
    limits.reserve(decoder.total_bytes()).map_err(|e| undecodable(e.to_string()))?;
    let decoded = image::DynamicImage::from_decoder(decoder).map_err(|e| undecodable(e.to_string()))?.into_rgb8();
    Ok(RgbImage { width, height, data: decoded.into_raw() })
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
