//! Image decoding and the camera model.

use ff3d::msgs::{CameraInfo, CompressedImage, Header, Image};
use ff3d::sensor::camera::{CameraError, CameraModel, Distortion};
use ff3d::sensor::image::{decode_compressed, decode_image, ImageError, RgbImage};

fn image(encoding: &str, channels: usize, width: u32, height: u32, pad: usize) -> Image {
    let step = width as usize * channels + pad;
    let mut data = vec![0xEEu8; step * height as usize];
    for y in 0..height as usize {
        for x in 0..width as usize {
            for c in 0..channels {
                data[y * step + x * channels + c] = (10 * c + x + 3 * y) as u8;
            }
        }
    }
    Image { header: Header::default(), height, width, encoding: encoding.into(), is_bigendian: 0, step: step as u32, data }
}

#[test]
fn decodes_each_encoding_honouring_step() {
    let (w, h) = (5, 3);
    for (enc, ch, order) in [("rgb8", 3, [0, 1, 2]), ("bgr8", 3, [2, 1, 0]), ("rgba8", 4, [0, 1, 2]), ("bgra8", 4, [2, 1, 0]), ("mono8", 1, [0, 0, 0])] {
        for pad in [0, 3] {
            let img = decode_image(&image(enc, ch, w, h, pad)).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let expect = order.map(|c| (10 * c + x as usize + 3 * y as usize) as u8);
                    assert_eq!(img.pixel(x, y), expect, "{enc} pad {pad} at {x},{y}");
                }
            }
        }
    }
}

#[test]
fn image_errors_name_the_problem() {
    let e = decode_image(&image("16UC1", 2, 4, 4, 0)).unwrap_err();
    assert_eq!(e, ImageError::UnsupportedEncoding("16UC1".into()));
    assert!(e.to_string().contains("16UC1"));
    let mut short = image("rgb8", 3, 4, 4, 0);
    short.data.truncate(40);
    assert!(matches!(decode_image(&short), Err(ImageError::Truncated { actual: 40, needed: 48, .. })));
    let mut step = image("rgb8", 3, 4, 4, 0);
    step.step = 11;
    assert!(matches!(decode_image(&step), Err(ImageError::StepTooSmall { .. })));
    // No pixels: refused at once (a height of 2^32 − 1 with width and step 0 passes the size
    // checks, and would loop over every empty row).
    let mut empty = image("rgb8", 3, 4, 4, 0);
    (empty.width, empty.height, empty.step, empty.data) = (0, u32::MAX, 0, Vec::new());
    assert_eq!(decode_image(&empty).unwrap_err(), ImageError::Empty { width: 0, height: u32::MAX });
}

/// A smooth test picture (JPEG keeps smooth pictures close).
fn picture(width: u32, height: u32) -> RgbImage {
    let mut img = RgbImage::new(width, height);
    for y in 0..height {
        for x in 0..width {
            img.set_pixel(x, y, [(2 * x) as u8, (3 * y) as u8, (x + y) as u8]);
        }
    }
    img
}

fn compressed(format: &str, data: Vec<u8>) -> CompressedImage {
    CompressedImage { header: Header::default(), format: format.into(), data }
}

/// PNG through the `image` crate's encoder, as the tests' independent writer.
fn png(img: &RgbImage) -> Vec<u8> {
    let mut out = Vec::new();
    image::ImageEncoder::write_image(image::codecs::png::PngEncoder::new(&mut out), &img.data, img.width, img.height, image::ExtendedColorType::Rgb8).unwrap();
    out
}

#[test]
fn decodes_compressed_images_as_image_transport_sends_them() {
    let img = picture(64, 48);
    // PNG is lossless: exactly the picture, under each format string image_transport writes
    // (and none: the signature tells).
    for format in ["png", "rgb8; png compressed bgr8", "bgr8; png compressed bgr8", ""] {
        assert_eq!(decode_compressed(&compressed(format, png(&img)), None).unwrap(), img, "format '{format}'");
    }
    // JPEG at image_transport's quality: close to the picture everywhere.
    let jpeg = img.to_jpeg_msg(Header::default()).unwrap();
    assert_eq!(jpeg.format, "rgb8; jpeg compressed bgr8");
    for format in [jpeg.format.as_str(), "jpeg", ""] {
        let back = decode_compressed(&compressed(format, jpeg.data.clone()), Some((64, 48))).unwrap();
        assert_eq!((back.width, back.height), (64, 48));
        let worst = back.data.iter().zip(&img.data).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
        assert!(worst <= 12, "format '{format}': a channel {worst} off");
    }
    // Grey JPEG (a mono8 camera): the same value in each channel.
    let mut grey = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut grey, 95).encode(&[128u8; 16 * 16], 16, 16, image::ExtendedColorType::L8).unwrap();
    let back = decode_compressed(&compressed("mono8; jpeg compressed mono8", grey), None).unwrap();
    assert!(back.data.chunks(3).all(|p| p[0] == p[1] && p[1] == p[2] && p[0].abs_diff(128) <= 2));
}

#[test]
fn compressed_image_errors_name_the_problem() {
    let img = picture(32, 32);
    for format in ["theora", "16UC1; compressedDepth png"] {
        let e = decode_compressed(&compressed(format, png(&img)), None).unwrap_err();
        assert_eq!(e, ImageError::UnsupportedFormat(format.into()));
        assert!(e.to_string().contains(format));
    }
    assert_eq!(decode_compressed(&compressed("", vec![1, 2, 3]), None).unwrap_err(), ImageError::UnsupportedFormat(String::new()));
    // Cut short: in its headers, and in its image data (where the decoder alone would fill
    // the rest with grey and succeed).
    let jpeg = img.to_jpeg_msg(Header::default()).unwrap();
    for keep in [jpeg.data.len() / 3, jpeg.data.len() - 20, jpeg.data.len() - 1] {
        let mut cut = jpeg.clone();
        cut.data.truncate(keep);
        let e = decode_compressed(&cut, None).unwrap_err();
        assert!(matches!(&e, ImageError::Undecodable { reason, .. } if reason.contains("cut short")), "{keep} bytes: {e}");
    }
    let mut padded = jpeg.clone();
    padded.data.extend_from_slice(&[0, 0, 0]);
    assert_eq!(decode_compressed(&padded, None).unwrap(), decode_compressed(&jpeg, None).unwrap(), "trailing zero padding");
    // Not what the format says.
    let e = decode_compressed(&compressed("jpeg", png(&img)), None).unwrap_err();
    assert!(matches!(&e, ImageError::Undecodable { format, .. } if format == "jpeg"), "{e}");
    let mut cut_png = compressed("png", png(&img));
    cut_png.data.truncate(cut_png.data.len() - 20);
    assert!(matches!(decode_compressed(&cut_png, None), Err(ImageError::Undecodable { .. })));
    // Another size than the camera's: refused before decoding.
    assert_eq!(decode_compressed(&jpeg, Some((1280, 720))).unwrap_err(), ImageError::SizeMismatch { width: 32, height: 32, camera_width: 1280, camera_height: 720 });
    // Headers claiming 65535 x 65535 pixels (12 GB of RGB), or 16385 x 16 (over the side
    // limit, a few hundred kB): refused, not allocated.
    let sof = jpeg.data.windows(2).position(|w| w == [0xFF, 0xC0]).expect("a baseline JPEG frame header");
    for (height, width) in [(0xFFFFu16, 0xFFFFu16), (16, 16_385)] {
        let mut huge = jpeg.clone();
        huge.data[sof + 5..sof + 7].copy_from_slice(&height.to_be_bytes());
        huge.data[sof + 7..sof + 9].copy_from_slice(&width.to_be_bytes());
        let e = decode_compressed(&huge, None).unwrap_err();
        assert!(matches!(&e, ImageError::Undecodable { reason, .. } if reason.to_lowercase().contains("limit")), "{width} x {height}: {e}");
    }
}

fn info(model: &str, d: Vec<f64>) -> CameraInfo {
    let mut i = CameraModel::pinhole(1280, 720, 910.0, 905.0, 641.5, 358.25).to_camera_info(Header::default());
    i.distortion_model = model.into();
    i.d = d;
    i
}

#[test]
fn pinhole_projection_and_pixel_centres() {
    let cam = CameraModel::from_camera_info(&info("plumb_bob", vec![0.0; 5])).unwrap();
    assert_eq!(cam.distortion, Distortion::None);
    let (u, v) = cam.project([0.1, -0.2, 2.0], 0.01).unwrap();
    assert!((u - (910.0 * 0.05 + 641.5)).abs() < 1e-12 && (v - (905.0 * -0.1 + 358.25)).abs() < 1e-12);
    assert_eq!(cam.project([0.0, 0.0, -1.0], 0.01), None);
    assert_eq!(cam.pixel_of(0.49, -0.5), Some((0, 0)));
    assert_eq!(cam.pixel_of(-0.51, 3.0), None);
    assert_eq!(cam.pixel_of(1279.49, 719.49), Some((1279, 719)));
    assert_eq!(cam.pixel_of(1279.5, 10.0), None);
}

#[test]
fn plumb_bob_matches_opencv_formula() {
    let d = vec![-0.28, 0.07, 0.0012, -0.0005, 0.01];
    let cam = CameraModel::from_camera_info(&info("plumb_bob", d.clone())).unwrap();
    for &(x, y, z) in &[(0.3, -0.2, 1.0), (-0.5, 0.4, 2.0), (0.0, 0.0, 1.0)] {
        let (a, b) = (x / z, y / z);
        let r2: f64 = a * a + b * b;
        let radial = 1.0 + d[0] * r2 + d[1] * r2 * r2 + d[4] * r2 * r2 * r2;
        let xd = a * radial + 2.0 * d[2] * a * b + d[3] * (r2 + 2.0 * a * a);
        let yd = b * radial + d[2] * (r2 + 2.0 * b * b) + 2.0 * d[3] * a * b;
        let (u, v) = cam.project([x, y, z], 0.0).unwrap();
        assert!((u - (910.0 * xd + 641.5)).abs() < 1e-9);
        assert!((v - (905.0 * yd + 358.25)).abs() < 1e-9);
    }
}

#[test]
fn equidistant_matches_kannala_brandt() {
    let d = vec![0.05, -0.01, 0.002, -0.0003];
    let cam = CameraModel::from_camera_info(&info("equidistant", d.clone())).unwrap();
    let (x, y, z) = (0.6f64, -0.3, 1.0);
    let r = (x * x + y * y).sqrt() / z;
    let th = r.atan();
    let thd = th + d[0] * th.powi(3) + d[1] * th.powi(5) + d[2] * th.powi(7) + d[3] * th.powi(9);
    let (u, v) = cam.project([x, y, z], 0.0).unwrap();
    assert!((u - (910.0 * thd / r * x / z + 641.5)).abs() < 1e-9);
    assert!((v - (905.0 * thd / r * y / z + 358.25)).abs() < 1e-9);
}

#[test]
fn camera_info_errors() {
    assert!(matches!(CameraModel::from_camera_info(&info("weird", vec![0.1; 5])), Err(CameraError::UnsupportedModel(_))));
    assert!(matches!(CameraModel::from_camera_info(&info("equidistant", vec![0.1; 5])), Err(CameraError::WrongCoefficientCount { .. })));
    let mut zero = info("plumb_bob", vec![0.0; 5]);
    zero.width = 0;
    assert!(matches!(CameraModel::from_camera_info(&zero), Err(CameraError::ZeroSize { .. })));
    let mut nan = info("plumb_bob", vec![0.0; 5]);
    nan.k[0] = f64::NAN;
    assert_eq!(CameraModel::from_camera_info(&nan), Err(CameraError::NonFinite));
    let mut neg = info("plumb_bob", vec![0.0; 5]);
    neg.k[4] = -1.0;
    assert!(matches!(CameraModel::from_camera_info(&neg), Err(CameraError::BadFocal { .. })));
}

#[test]
fn a_distorted_lens_refuses_points_beyond_where_its_polynomial_turns_back() {
    // plumb_bob with k1 = -0.2 alone: r_d = r (1 - 0.2 r²) grows up to r = 1/sqrt(0.6)
    // (52° off axis), then falls, so a point 68° to the right would land in the image's left
    // half, mirrored. A Lidar sees such points; they are outside the camera's view.
    let mut i = CameraModel::pinhole(640, 360, 448.0, 448.0, 319.5, 179.5).to_camera_info(Header::default());
    i.d = vec![-0.2, 0.0, 0.0, 0.0, 0.0];
    let cam = CameraModel::from_camera_info(&i).unwrap();
    let turn = (1.0f64 / 0.6).sqrt();
    assert!((cam.max_radius() - turn).abs() < 3e-3, "{} against {turn}", cam.max_radius());
    // Folded back into the image under the polynomial, refused by the model.
    let folded = [2.5, 0.0, 1.0];
    let r = 2.5f64;
    let u_poly = 448.0 * r * (1.0 - 0.2 * r * r) + 319.5;
    assert!((0.0..640.0).contains(&u_poly), "{u_poly}");
    assert_eq!(cam.project(folded, 0.0), None);
    // Inside the turn: the polynomial itself, and the pixel grows with the angle.
    let mut last = f64::NEG_INFINITY;
    for k in 0..200 {
        let r = turn * 0.999 * k as f64 / 199.0;
        let (u, _) = cam.project([r, 0.0, 1.0], 0.0).unwrap();
        assert!((u - (448.0 * r * (1.0 - 0.2 * r * r) + 319.5)).abs() < 1e-9);
        assert!(u > last);
        last = u;
    }
    // Through the colouriser: counted outside, not coloured.
    let image = ff3d::sensor::image::RgbImage { width: 640, height: 360, data: vec![200; 640 * 360 * 3] };
    let (_, stats) = ff3d::sensor::colorize::colorize(&[[2.5, 0.0, 1.0], [0.2, 0.0, 1.0]], &ff3d::geometry::Iso::identity(), &cam, &image, &Default::default()).unwrap();
    assert_eq!((stats.outside, stats.colored), (1, 1));
    // A fisheye likewise: θ_d = θ (1 - 0.3 θ²) turns at θ = 1/sqrt(0.9).
    let mut f = i.clone();
    f.distortion_model = "equidistant".into();
    f.d = vec![-0.3, 0.0, 0.0, 0.0];
    let fish = CameraModel::from_camera_info(&f).unwrap();
    let theta_turn = (1.0f64 / 0.9).sqrt();
    assert!((fish.max_radius().atan() - theta_turn).abs() < 1e-3, "{}", fish.max_radius().atan());
    // An undistorted camera has no such limit.
    assert_eq!(CameraModel::from_camera_info(&info("plumb_bob", vec![0.0; 5])).unwrap().max_radius(), f64::INFINITY);
}

#[test]
fn rational_polynomial_thin_prism_terms_match_opencv_and_tilt_is_refused() {
    let d = vec![-0.28, 0.07, 0.0012, -0.0005, 0.01, 0.02, -0.01, 0.003, 0.004, -0.002, 0.003, 0.001];
    let cam = CameraModel::from_camera_info(&info("rational_polynomial", d.clone())).unwrap();
    for &(x, y, z) in &[(0.3, -0.2, 1.0), (-0.5, 0.4, 2.0), (0.1, 0.05, 1.5)] {
        // OpenCV's projectPoints, written out.
        let (a, b) = (x / z, y / z);
        let r2: f64 = a * a + b * b;
        let (r4, r6) = (r2 * r2, r2 * r2 * r2);
        let radial = (1.0 + d[0] * r2 + d[1] * r4 + d[4] * r6) / (1.0 + d[5] * r2 + d[6] * r4 + d[7] * r6);
        let xd = a * radial + 2.0 * d[2] * a * b + d[3] * (r2 + 2.0 * a * a) + d[8] * r2 + d[9] * r4;
        let yd = b * radial + d[2] * (r2 + 2.0 * b * b) + 2.0 * d[3] * a * b + d[10] * r2 + d[11] * r4;
        let (u, v) = cam.project([x, y, z], 0.0).unwrap();
        assert!((u - (910.0 * xd + 641.5)).abs() < 1e-9 && (v - (905.0 * yd + 358.25)).abs() < 1e-9);
    }
    // 14 coefficients with zero tilt are the 12; a tilt is refused; CameraInfo round-trips.
    let mut d14 = d.clone();
    d14.extend([0.0, 0.0]);
    assert_eq!(CameraModel::from_camera_info(&info("rational_polynomial", d14.clone())).unwrap(), cam);
    d14[12] = 0.01;
    assert_eq!(CameraModel::from_camera_info(&info("rational_polynomial", d14)), Err(CameraError::Tilted));
    let back = CameraModel::from_camera_info(&cam.to_camera_info(Header::default())).unwrap();
    assert_eq!(back, cam);
    // An empty model: undistorted with zeros, unknown with coefficients.
    assert_eq!(CameraModel::from_camera_info(&info("", vec![])).unwrap().distortion, Distortion::None);
    assert_eq!(CameraModel::from_camera_info(&info("", vec![0.1, 0.0, 0.0, 0.0, 0.0])), Err(CameraError::NoModel));
}

#[test]
fn binning_roi_skew_and_rectified_images_project_as_image_geometry_does() {
    let full = CameraModel::from_camera_info(&info("plumb_bob", vec![-0.1, 0.01, 0.0, 0.0, 0.0])).unwrap();
    let points = [[0.3, -0.2, 1.0], [-0.4, 0.1, 2.0], [0.05, 0.02, 1.2]];
    // Binning 2 x 4: a 640 x 180 image whose pixel (u, v) is the full image's (2u, 4v).
    let mut binned = info("plumb_bob", vec![-0.1, 0.01, 0.0, 0.0, 0.0]);
    (binned.binning_x, binned.binning_y) = (2, 4);
    let b = CameraModel::from_camera_info(&binned).unwrap();
    assert_eq!((b.width, b.height), (640, 180));
    // A region of interest: its pixel (u, v) is the full image's (u + 100, v + 50).
    let mut roi = info("plumb_bob", vec![-0.1, 0.01, 0.0, 0.0, 0.0]);
    roi.roi = ff3d::msgs::RegionOfInterest { x_offset: 100, y_offset: 50, width: 640, height: 360, do_rectify: false };
    let r = CameraModel::from_camera_info(&roi).unwrap();
    assert_eq!((r.width, r.height), (640, 360));
    for p in points {
        let (u, v) = full.project(p, 0.0).unwrap();
        let (ub, vb) = b.project(p, 0.0).unwrap();
        assert!((ub * 2.0 - u).abs() < 1e-9 && (vb * 4.0 - v).abs() < 1e-9);
        let (ur, vr) = r.project(p, 0.0).unwrap();
        assert!((ur + 100.0 - u).abs() < 1e-9 && (vr + 50.0 - v).abs() < 1e-9);
    }
    roi.roi.width = 1200;
    assert!(matches!(CameraModel::from_camera_info(&roi), Err(CameraError::BadRoi { .. })));
    // A skewed K: u = fx x + s y + cx, and the pixel's ray inverts it.
    let mut skewed = info("plumb_bob", vec![0.0; 5]);
    skewed.k[1] = 7.5;
    let s = CameraModel::from_camera_info(&skewed).unwrap();
    let (u, v) = s.project([0.3, -0.2, 2.0], 0.0).unwrap();
    assert!((u - (910.0 * 0.15 + 7.5 * -0.1 + 641.5)).abs() < 1e-9 && (v - (905.0 * -0.1 + 358.25)).abs() < 1e-9);
    let ray = s.ray_through_pixel(u, v);
    assert!((ray[0] - 0.15).abs() < 1e-12 && (ray[1] + 0.1).abs() < 1e-12);
    // Rectified images: P (here another focal length and principal point), no distortion.
    let mut rect = info("plumb_bob", vec![-0.1, 0.01, 0.0, 0.0, 0.0]);
    rect.p = [880.0, 0.0, 630.0, 0.0, 0.0, 878.0, 355.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let pr = CameraModel::from_camera_info_rectified(&rect).unwrap();
    assert_eq!(pr.distortion, Distortion::None);
    let (u, v) = pr.project([0.3, -0.2, 1.0], 0.0).unwrap();
    assert!((u - (880.0 * 0.3 + 630.0)).abs() < 1e-9 && (v - (878.0 * -0.2 + 355.0)).abs() < 1e-9);
    let mut rotated = rect.clone();
    rotated.r = [0.99985, -0.01745, 0.0, 0.01745, 0.99985, 0.0, 0.0, 0.0, 1.0];
    assert_eq!(CameraModel::from_camera_info_rectified(&rotated), Err(CameraError::RectificationRotation));
    // A raw image ignores P and R: a broken P does not stop it.
    rotated.p[0] = f64::NAN;
    assert!(CameraModel::from_camera_info(&rotated).is_ok());
    rect.p[3] = -45.0;
    assert!(matches!(CameraModel::from_camera_info_rectified(&rect), Err(CameraError::StereoTranslation { .. })));
    rect.p = [0.0; 12];
    assert!(matches!(CameraModel::from_camera_info_rectified(&rect), Err(CameraError::BadFocal { matrix: "P", .. })));
}
