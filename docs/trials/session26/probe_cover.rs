//! Session 26 probe (not in the suite: it prints): how evenly the simulator's rosette covers a
//! fruit-sized patch, one scan and five. For each grid point (0.5 mm) of a 40 mm disc at 0.7 m,
//! the distance to the nearest ray: the petals leave gaps of 10-20 mm off the pattern's centre
//! even after five scans, so the returns' own density cannot say where a ray returned nothing.
//! Copy into `tests/`, then `cargo test --release --test probe_cover -- --ignored --nocapture`.
use nalgebra::Vector3;
#[test]
#[ignore]
fn probe_rosette_cover() {
    let lidar = ff3d::sim::sensors::LidarConfig::default();
    let pats: Vec<Vec<Vector3<f64>>> = (0..5).map(|k| ff3d::sim::sensors::lidar_directions(&lidar, k).unwrap().into_iter().map(|d| d.normalize()).collect()).collect();
    for &(cy, cz) in &[(0.0, 0.0), (0.15, 0.05), (0.3, 0.1), (0.45, 0.0), (0.1, 0.5)] {
        let axis = Vector3::new(1.0, cy, cz).normalize();
        for scans in [1usize, 5] {
            // rays within 0.1 rad of axis
            let mut pts: Vec<(f64, f64)> = Vec::new();
            let u = axis.cross(&Vector3::z()).normalize();
            let w = axis.cross(&u);
            for p in &pats[..scans] { for d in p { if d.dot(&axis) > 0.995 { let t = d / d.dot(&axis); pts.push((t.dot(&u) * 700.0, t.dot(&w) * 700.0)); } } }
            // grid within 40 mm radius
            let mut dists = Vec::new();
            let mut g = -40.0;
            while g <= 40.0 { let mut h = -40.0; while h <= 40.0 { if g*g+h*h < 1600.0 { let m = pts.iter().map(|(a,b)| (a-g).powi(2)+(b-h).powi(2)).fold(f64::MAX, f64::min).sqrt(); dists.push(m);} h += 0.5; } g += 0.5; }
            dists.sort_by(|a,b| a.partial_cmp(b).unwrap());
            let q = |f: f64| dists[((dists.len() - 1) as f64 * f) as usize];
            let n_in = pts.iter().filter(|(a,b)| a*a+b*b < 1600.0).count();
            eprintln!("axis ({cy},{cz}) scans {scans}: rays in 40mm disc {n_in} ({:.2}/mm2)  nearest-ray dist mm: med {:.2} p90 {:.2} p99 {:.2} max {:.2}", n_in as f64 / (std::f64::consts::PI*1600.0), q(0.5), q(0.9), q(0.99), q(1.0));
        }
    }
}
