//! Axis-aligned 3D boxes: IoU, DIoU and non-maximum suppression.

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Box3 {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Box3 {
    pub fn from_center_size(c: [f64; 3], s: [f64; 3]) -> Self {
        Box3 { min: [c[0] - s[0] / 2.0, c[1] - s[1] / 2.0, c[2] - s[2] / 2.0], max: [c[0] + s[0] / 2.0, c[1] + s[1] / 2.0, c[2] + s[2] / 2.0] }
    }
    pub fn center(&self) -> [f64; 3] {
        [(self.min[0] + self.max[0]) / 2.0, (self.min[1] + self.max[1]) / 2.0, (self.min[2] + self.max[2]) / 2.0]
    }
    pub fn size(&self) -> [f64; 3] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2]]
    }
    pub fn volume(&self) -> f64 {
        self.size().iter().map(|v| v.max(0.0)).product()
    }
}

/// Volume of the intersection.
pub fn intersection(a: &Box3, b: &Box3) -> f64 {
    (0..3).map(|k| (a.max[k].min(b.max[k]) - a.min[k].max(b.min[k])).max(0.0)).product()
}

pub fn iou(a: &Box3, b: &Box3) -> f64 {
    let i = intersection(a, b);
    let u = a.volume() + b.volume() - i;
    if u > 0.0 { i / u } else { 0.0 }
}

/// Distance-IoU: IoU − ρ²/c², ρ the centre distance and c the diagonal of the smallest box
/// enclosing both (Zheng et al. 2020). The loss is 1 − DIoU.
pub fn diou(a: &Box3, b: &Box3) -> f64 {
    let (ca, cb) = (a.center(), b.center());
    let rho2: f64 = (0..3).map(|k| (ca[k] - cb[k]).powi(2)).sum();
    let c2: f64 = (0..3).map(|k| (a.max[k].max(b.max[k]) - a.min[k].min(b.min[k])).powi(2)).sum();
    iou(a, b) - if c2 > 0.0 { rho2 / c2 } else { 0.0 }
}

/// Greedy NMS: indices kept, highest score first; a box is dropped when its IoU with a
/// kept one exceeds `iou_threshold`.
pub fn nms(boxes: &[Box3], scores: &[f64], iou_threshold: f64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|a, b| scores[*b].total_cmp(&scores[*a]).then(a.cmp(b)));
    let mut keep: Vec<usize> = Vec::new();
    for i in order {
        if keep.iter().all(|k| iou(&boxes[*k], &boxes[i]) <= iou_threshold) {
            keep.push(i);
        }
    }
    keep
}
