//! `sensor_msgs/PointCloud2` to plain points and back.
//!
//! Reads any layout a driver emits: x/y/z as float32 or float64, optional intensity and
//! rgb/rgba, arbitrary offsets and `point_step`, padding, organized clouds with `row_step`,
//! either byte order. Points with a non-finite coordinate are skipped and counted.

use crate::msgs::{Header, PointCloud2, PointField};

/// Points of one cloud, in the cloud's frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Points {
    pub xyz: Vec<[f32; 3]>,
    /// Present when the cloud has an `intensity` field.
    pub intensity: Option<Vec<f32>>,
    /// Present when the cloud has an `rgb` or `rgba` field.
    pub rgb: Option<Vec<[u8; 3]>>,
}

impl Points {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
}

/// What reading a cloud skipped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CloudStats {
    /// Points in the message (`width * height`).
    pub total: usize,
    /// Points dropped for a NaN or infinite coordinate.
    pub non_finite: usize,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CloudError {
    #[error("PointCloud2 has no '{0}' field")]
    MissingField(&'static str),
    #[error("PointCloud2 field '{name}' has datatype {datatype}, expected {expected}")]
    FieldType { name: String, datatype: u8, expected: &'static str },
    #[error("PointCloud2 field '{name}' (offset {offset}, {size} bytes) does not fit in point_step {point_step}")]
    FieldOutsidePoint { name: String, offset: u32, size: u32, point_step: u32 },
    #[error("PointCloud2 point_step is 0 but the cloud has {0} points")]
    ZeroPointStep(usize),
    #[error("PointCloud2 row_step {row_step} is less than width {width} x point_step {point_step}")]
    RowStepTooSmall { row_step: u32, width: u32, point_step: u32 },
    #[error("PointCloud2 data has {actual} bytes, but height {height} x row_step {row_step} needs {needed}")]
    Truncated { actual: usize, needed: u64, height: u32, row_step: u32 },
}

fn datatype_size(datatype: u8) -> Option<u32> {
    Some(match datatype {
        PointField::INT8 | PointField::UINT8 => 1,
        PointField::INT16 | PointField::UINT16 => 2,
        PointField::INT32 | PointField::UINT32 | PointField::FLOAT32 => 4,
        PointField::FLOAT64 => 8,
        _ => return None,
    })
}

/// A located field: byte offset and datatype.
#[derive(Clone, Copy)]
struct Field {
    offset: usize,
    datatype: u8,
}

fn find_field(cloud: &PointCloud2, name: &str) -> Result<Option<Field>, CloudError> {
    let Some(f) = cloud.fields.iter().find(|f| f.name == name) else { return Ok(None) };
    let size = datatype_size(f.datatype).ok_or_else(|| CloudError::FieldType {
        name: f.name.clone(),
        datatype: f.datatype,
        expected: "a PointField datatype 1..=8",
    })?;
    let end = f.offset as u64 + size as u64 * f.count.max(1) as u64;
    if end > cloud.point_step as u64 {
        return Err(CloudError::FieldOutsidePoint { name: f.name.clone(), offset: f.offset, size, point_step: cloud.point_step });
    }
    Ok(Some(Field { offset: f.offset as usize, datatype: f.datatype }))
}

#[inline]
fn bytes<const N: usize>(p: &[u8], at: usize, big_endian: bool) -> [u8; N] {
    let mut b: [u8; N] = p[at..at + N].try_into().expect("field bounds checked against point_step");
    if big_endian {
        b.reverse();
    }
    b
}

/// Reads one numeric field as f64 (any PointField datatype).
#[inline]
fn read_number(p: &[u8], f: Field, be: bool) -> f64 {
    let o = f.offset;
    match f.datatype {
        PointField::INT8 => p[o] as i8 as f64,
        PointField::UINT8 => p[o] as f64,
        PointField::INT16 => i16::from_le_bytes(bytes(p, o, be)) as f64,
        PointField::UINT16 => u16::from_le_bytes(bytes(p, o, be)) as f64,
        PointField::INT32 => i32::from_le_bytes(bytes(p, o, be)) as f64,
        PointField::UINT32 => u32::from_le_bytes(bytes(p, o, be)) as f64,
        PointField::FLOAT32 => f32::from_le_bytes(bytes(p, o, be)) as f64,
        _ => f64::from_le_bytes(bytes(p, o, be)),
    }
}

/// Reads the 32 bits of a packed rgb/rgba field (PCL packs 0x00RRGGBB into a float32).
#[inline]
fn read_packed_rgb(p: &[u8], f: Field, be: bool) -> [u8; 3] {
    let v = u32::from_le_bytes(bytes(p, f.offset, be));
    [(v >> 16) as u8, (v >> 8) as u8, v as u8]
}

/// Converts a cloud to points, skipping non-finite ones.
pub fn read_points(cloud: &PointCloud2) -> Result<(Points, CloudStats), CloudError> {
    let total = cloud.width as usize * cloud.height as usize;
    let mut stats = CloudStats { total, non_finite: 0 };
    if total == 0 {
        return Ok((Points::default(), stats));
    }
    let coord = |name: &'static str| -> Result<Field, CloudError> {
        let f = find_field(cloud, name)?.ok_or(CloudError::MissingField(name))?;
        if f.datatype != PointField::FLOAT32 && f.datatype != PointField::FLOAT64 {
            return Err(CloudError::FieldType { name: name.into(), datatype: f.datatype, expected: "FLOAT32 or FLOAT64" });
        }
        Ok(f)
    };
    let (fx, fy, fz) = (coord("x")?, coord("y")?, coord("z")?);
    let intensity = find_field(cloud, "intensity")?;
    let rgb = match find_field(cloud, "rgb")? {
        Some(f) => Some(f),
        None => find_field(cloud, "rgba")?,
    };
    if let Some(f) = rgb {
        if datatype_size(f.datatype) != Some(4) {
            let name = if find_field(cloud, "rgb")?.is_some() { "rgb" } else { "rgba" };
            return Err(CloudError::FieldType { name: name.into(), datatype: f.datatype, expected: "a 4-byte packed FLOAT32 or UINT32" });
        }
    }
    if cloud.point_step == 0 {
        return Err(CloudError::ZeroPointStep(total));
    }
    let point_step = cloud.point_step as usize;
    if (cloud.row_step as u64) < cloud.width as u64 * cloud.point_step as u64 {
        return Err(CloudError::RowStepTooSmall { row_step: cloud.row_step, width: cloud.width, point_step: cloud.point_step });
    }
    // The last row needs only width * point_step bytes, but drivers always send full rows.
    let needed = cloud.height as u64 * cloud.row_step as u64;
    if (cloud.data.len() as u64) < needed {
        return Err(CloudError::Truncated { actual: cloud.data.len(), needed, height: cloud.height, row_step: cloud.row_step });
    }

    let be = cloud.is_bigendian;
    let mut out = Points {
        xyz: Vec::with_capacity(total),
        intensity: intensity.map(|_| Vec::with_capacity(total)),
        rgb: rgb.map(|_| Vec::with_capacity(total)),
    };
    let all_f32_le = !be && [fx, fy, fz].iter().all(|f| f.datatype == PointField::FLOAT32);
    for row in 0..cloud.height as usize {
        let row_data = &cloud.data[row * cloud.row_step as usize..][..cloud.width as usize * point_step];
        for p in row_data.chunks_exact(point_step) {
            let xyz = if all_f32_le {
                let f = |f: Field| f32::from_le_bytes(p[f.offset..f.offset + 4].try_into().unwrap());
                [f(fx), f(fy), f(fz)]
            } else {
                [read_number(p, fx, be) as f32, read_number(p, fy, be) as f32, read_number(p, fz, be) as f32]
            };
            if !xyz.iter().all(|c| c.is_finite()) {
                stats.non_finite += 1;
                continue;
            }
            out.xyz.push(xyz);
            if let (Some(f), Some(v)) = (intensity, out.intensity.as_mut()) {
                v.push(read_number(p, f, be) as f32);
            }
            if let (Some(f), Some(v)) = (rgb, out.rgb.as_mut()) {
                v.push(read_packed_rgb(p, f, be));
            }
        }
    }
    Ok((out, stats))
}

/// Builds an unorganized little-endian cloud with float32 x, y, z and, when given,
/// float32 intensity and packed float32 `rgb` (0x00RRGGBB, as PCL and RViz expect).
pub fn build_cloud(header: Header, xyz: &[[f32; 3]], intensity: Option<&[f32]>, rgb: Option<&[[u8; 3]]>) -> PointCloud2 {
    let mut fields = vec![
        PointField::new("x", 0, PointField::FLOAT32, 1),
        PointField::new("y", 4, PointField::FLOAT32, 1),
        PointField::new("z", 8, PointField::FLOAT32, 1),
    ];
    let mut step = 12u32;
    if intensity.is_some() {
        fields.push(PointField::new("intensity", step, PointField::FLOAT32, 1));
        step += 4;
    }
    if rgb.is_some() {
        fields.push(PointField::new("rgb", step, PointField::FLOAT32, 1));
        step += 4;
    }
    let mut data = Vec::with_capacity(xyz.len() * step as usize);
    for (i, p) in xyz.iter().enumerate() {
        for c in p {
            data.extend_from_slice(&c.to_le_bytes());
        }
        if let Some(v) = intensity {
            data.extend_from_slice(&v[i].to_le_bytes());
        }
        if let Some(v) = rgb {
            let [r, g, b] = v[i];
            let packed = (r as u32) << 16 | (g as u32) << 8 | b as u32;
            data.extend_from_slice(&packed.to_le_bytes());
        }
    }
    PointCloud2 {
        header,
        height: 1,
        width: xyz.len() as u32,
        fields,
        is_bigendian: false,
        point_step: step,
        row_step: step * xyz.len() as u32,
        data,
        is_dense: xyz.iter().all(|p| p.iter().all(|c| c.is_finite())),
    }
}
