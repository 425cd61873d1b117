//! PointCloud2 layouts a real driver emits.

use ff3d::msgs::{Header, PointCloud2, PointField};
use ff3d::sensor::pointcloud::{build_cloud, read_points, CloudError};

/// Encodes values into a cloud by hand, field by field (the independent writer).
struct Layout {
    fields: Vec<PointField>,
    point_step: u32,
    big_endian: bool,
}

fn put(buf: &mut [u8], datatype: u8, v: f64, be: bool) {
    let mut bytes: Vec<u8> = match datatype {
        PointField::FLOAT32 => (v as f32).to_le_bytes().to_vec(),
        PointField::FLOAT64 => v.to_le_bytes().to_vec(),
        PointField::UINT8 => vec![v as u8],
        PointField::UINT16 => (v as u16).to_le_bytes().to_vec(),
        PointField::INT16 => (v as i16).to_le_bytes().to_vec(),
        PointField::UINT32 => (v as u32).to_le_bytes().to_vec(),
        _ => unreachable!(),
    };
    if be {
        bytes.reverse();
    }
    buf[..bytes.len()].copy_from_slice(&bytes);
}

fn make(layout: &Layout, width: u32, height: u32, row_pad: u32, values: &dyn Fn(usize, &str) -> f64) -> PointCloud2 {
    let row_step = width * layout.point_step + row_pad;
    let mut data = vec![0xAAu8; (row_step * height) as usize];
    for r in 0..height as usize {
        for c in 0..width as usize {
            let i = r * width as usize + c;
            let base = r * row_step as usize + c * layout.point_step as usize;
            for f in &layout.fields {
                put(&mut data[base + f.offset as usize..], f.datatype, values(i, &f.name), layout.big_endian);
            }
        }
    }
    PointCloud2 {
        header: Header::default(),
        height,
        width,
        fields: layout.fields.clone(),
        is_bigendian: layout.big_endian,
        point_step: layout.point_step,
        row_step,
        data,
        is_dense: true,
    }
}

fn coord(i: usize, name: &str) -> f64 {
    match name {
        "x" => i as f64 * 0.5,
        "y" => -(i as f64) * 0.25,
        "z" => 1.0 + i as f64,
        "intensity" => (i * 3) as f64,
        "rgb" | "rgba" => ((i as u32 * 40) << 16 | 0x0000_8000 | (i as u32 & 0xff)) as f64,
        _ => 0.0,
    }
}

fn check(cloud: &PointCloud2, n: usize) -> ff3d::sensor::pointcloud::Points {
    let (pts, stats) = read_points(cloud).unwrap();
    assert_eq!(stats.total, n);
    assert_eq!(pts.len(), n);
    for (i, p) in pts.xyz.iter().enumerate() {
        assert_eq!(*p, [coord(i, "x") as f32, coord(i, "y") as f32, coord(i, "z") as f32]);
    }
    pts
}

#[test]
fn float32_with_intensity_and_padding() {
    // Livox-like: x y z intensity, then 4 padding bytes (point_step 20).
    let layout = Layout {
        fields: vec![
            PointField::new("x", 0, 7, 1),
            PointField::new("y", 4, 7, 1),
            PointField::new("z", 8, 7, 1),
            PointField::new("intensity", 12, 7, 1),
        ],
        point_step: 20,
        big_endian: false,
    };
    let pts = check(&make(&layout, 7, 1, 0, &coord), 7);
    assert_eq!(pts.intensity.unwrap()[3], 9.0);
    assert!(pts.rgb.is_none());
}

#[test]
fn float64_coordinates_arbitrary_offsets_and_uint16_intensity() {
    let layout = Layout {
        fields: vec![
            PointField::new("intensity", 0, PointField::UINT16, 1),
            PointField::new("z", 2, 8, 1),
            PointField::new("x", 10, 8, 1),
            PointField::new("y", 18, 8, 1),
        ],
        point_step: 32,
        big_endian: false,
    };
    let pts = check(&make(&layout, 5, 1, 0, &coord), 5);
    assert_eq!(pts.intensity.unwrap()[4], 12.0);
}

#[test]
fn organized_cloud_with_row_padding() {
    let layout = Layout {
        fields: vec![PointField::new("x", 0, 7, 1), PointField::new("y", 4, 7, 1), PointField::new("z", 8, 7, 1), PointField::new("rgb", 16, 7, 1)],
        point_step: 32,
        big_endian: false,
    };
    let cloud = make(&layout, 4, 3, 24, &|i, n| if n == "rgb" { f32::from_bits(0x00_12_34_56 + i as u32) as f64 } else { coord(i, n) });
    let pts = check(&cloud, 12);
    assert_eq!(pts.rgb.unwrap()[2], [0x12, 0x34, 0x58]);
}

#[test]
fn big_endian_cloud() {
    let layout = Layout {
        fields: vec![PointField::new("x", 0, 7, 1), PointField::new("y", 4, 7, 1), PointField::new("z", 8, 8, 1), PointField::new("rgba", 16, PointField::UINT32, 1)],
        point_step: 20,
        big_endian: true,
    };
    let pts = check(&make(&layout, 6, 2, 0, &coord), 12);
    assert_eq!(pts.rgb.unwrap()[5], [200, 0x80, 5]);
}

#[test]
fn nan_and_inf_points_are_skipped_and_counted() {
    let layout = Layout {
        fields: vec![PointField::new("x", 0, 7, 1), PointField::new("y", 4, 7, 1), PointField::new("z", 8, 7, 1)],
        point_step: 12,
        big_endian: false,
    };
    let cloud = make(&layout, 10, 1, 0, &|i, n| match (i, n) {
        (2, "x") => f64::NAN,
        (5, "z") => f64::INFINITY,
        (7, "y") => f64::NEG_INFINITY,
        _ => coord(i, n),
    });
    let (pts, stats) = read_points(&cloud).unwrap();
    assert_eq!((stats.total, stats.non_finite, pts.len()), (10, 3, 7));
    assert_eq!(pts.xyz[2], [coord(3, "x") as f32, coord(3, "y") as f32, coord(3, "z") as f32]);
}

#[test]
fn inconsistent_sizes_are_clear_errors() {
    let good = build_cloud(Header::default(), &[[1.0, 2.0, 3.0]; 10], None, None);
    let mut truncated = good.clone();
    truncated.data.truncate(100);
    assert!(matches!(read_points(&truncated), Err(CloudError::Truncated { actual: 100, needed: 120, .. })));
    let mut small_row = good.clone();
    small_row.row_step = 12;
    assert!(matches!(read_points(&small_row), Err(CloudError::RowStepTooSmall { .. })));
    let mut no_z = good.clone();
    no_z.fields.retain(|f| f.name != "z");
    assert_eq!(read_points(&no_z), Err(CloudError::MissingField("z")));
    let mut outside = good.clone();
    outside.fields[2].offset = 10;
    assert!(matches!(read_points(&outside), Err(CloudError::FieldOutsidePoint { .. })));
    let mut int_x = good.clone();
    int_x.fields[0].datatype = PointField::INT32;
    assert!(matches!(read_points(&int_x), Err(CloudError::FieldType { .. })));
    let mut bad_type = good.clone();
    bad_type.fields[1].datatype = 42;
    assert!(matches!(read_points(&bad_type), Err(CloudError::FieldType { .. })));
    let mut zero_step = good.clone();
    zero_step.point_step = 0;
    zero_step.row_step = 0;
    assert!(read_points(&zero_step).is_err());
    let empty = build_cloud(Header::default(), &[], None, None);
    assert_eq!(read_points(&empty).unwrap().0.len(), 0);
    let err = read_points(&truncated).unwrap_err().to_string();
    assert!(err.contains("100 bytes") && err.contains("120"), "{err}");
}

#[test]
fn built_cloud_has_packed_float_rgb_and_reads_back() {
    let xyz = [[0.5f32, -1.0, 2.0], [3.0, 4.0, 5.0]];
    let rgb = [[255u8, 128, 1], [0, 10, 20]];
    let cloud = build_cloud(Header::new(Default::default(), "base_link"), &xyz, Some(&[1.0, 2.0]), Some(&rgb));
    let names: Vec<_> = cloud.fields.iter().map(|f| (f.name.as_str(), f.offset, f.datatype)).collect();
    assert_eq!(names, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("rgb", 16, 7)]);
    assert_eq!((cloud.point_step, cloud.row_step, cloud.height, cloud.width), (20, 40, 1, 2));
    assert_eq!(&cloud.data[16..20], &0x00FF8001u32.to_le_bytes());
    let (pts, _) = read_points(&cloud).unwrap();
    assert_eq!(pts.xyz, xyz);
    assert_eq!(pts.rgb.unwrap(), rgb);
}

#[test]
fn random_clouds_never_panic() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    for _ in 0..3000 {
        let n_fields = rng.random_range(0..5);
        let names = ["x", "y", "z", "intensity", "rgb", "rgba"];
        let cloud = PointCloud2 {
            fields: (0..n_fields)
                .map(|_| PointField::new(names[rng.random_range(0..names.len())], rng.random_range(0..40), rng.random_range(0..10), rng.random_range(0..3)))
                .collect(),
            height: rng.random_range(0..4),
            width: rng.random_range(0..20),
            point_step: rng.random_range(0..40),
            row_step: rng.random_range(0..400),
            is_bigendian: rng.random(),
            data: (0..rng.random_range(0..600)).map(|_| rng.random()).collect(),
            ..Default::default()
        };
        let _ = read_points(&cloud);
    }
}
