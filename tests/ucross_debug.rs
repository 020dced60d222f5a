//! Throw-away diagnosis of the ushape-tool crossing error (not to be committed).

use cellcal::cli::simulate::{simulate, SimulateArgs};
use cellcal::geometry::{Pose, Rot, Vec3};
use cellcal::sim::truth::Truth;
use cellcal::solve::fourpoint::{self, FourPointConfig};

fn parse_pos(s: &str) -> Option<Vec3> {
    let a = s.find('[')?;
    let b = s[a..].find(']')? + a;
    let v: Vec<f64> = s[a + 1..b]
        .split(',')
        .filter_map(|x| x.trim().parse().ok())
        .collect();
    (v.len() == 3).then(|| Vec3::new(v[0], v[1], v[2]))
}

#[test]
#[ignore]
fn diagnose() {
    let seeds: Vec<u64> = std::env::var("SEEDS")
        .unwrap_or("1,2,3,4,5".into())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let speed: f64 = std::env::var("SPEED")
        .unwrap_or("300".into())
        .parse()
        .unwrap();
    for seed in seeds {
        let args = SimulateArgs {
            procedure: "ushape-tool".into(),
            seed,
            speed: Some(speed),
            json: true,
            realtime: false,
            no_latency_compensation: false,
        };
        let mut log = Vec::new();
        let reports = simulate(&args, &mut |l| log.push(l)).expect("runs");
        let (truth, _nominal) = Truth::draw(seed);
        let (x_true, gap) = truth.utool.crossing().unwrap();
        let [b1, b2] = truth.utool.beams;
        let n = b1.dir().cross(&b2.dir()).normalize();
        let n = if n.z < 0.0 { -n } else { n };
        let inplane = |d: Vec3| d - n * n.dot(&d);
        let rod = truth.rod;
        let home = cellcal::geometry::rot_from_abb([0.0, 1.0, 0.0, 0.0]).unwrap();
        // where the real rod axis meets the true beam plane for a flange pose
        let pierce = |p: &Pose| {
            let a = p.transform_point(&rod.axis_point_e);
            let u = p.transform_vector(&rod.dir_e);
            let t = (x_true - a).dot(&n) / u.dot(&n);
            a + u * t
        };
        println!(
            "seed {seed}: gap {gap:.4}, normal {n:?}, report crossing err {:?} pos err vec {:?}",
            reports[0].crossing_error_mm, reports[0].position_error_vec_mm
        );
        let mut tips = Vec::new();
        let tilt = 12.0f64.to_radians();
        let (u, v) = (Vec3::x(), Vec3::y());
        for line in &log {
            if line.contains("END LOOP ->") {
                let f = parse_pos(line.split("->").nth(1).unwrap()).unwrap();
                let p = Pose::new(f, home);
                let d = pierce(&p) - x_true;
                println!(
                    "  loop: in-plane miss {:?} |{:.4}|",
                    inplane(d),
                    inplane(d).norm()
                );
            }
            if line.contains("END TIP ->") {
                let f = parse_pos(line.split("->").nth(1).unwrap()).unwrap();
                let k = tips.len();
                let phi = (k as f64) * 90f64.to_radians();
                let ax = u * phi.cos() + v * phi.sin();
                let rk = Rot::from_axis_angle(&nalgebra::Unit::new_normalize(ax), tilt) * home;
                let p = Pose::new(f, rk);
                let tcp = p.transform_point(&rod.tip_e) - x_true;
                let miss = inplane(pierce(&p) - x_true);
                println!(
                    "  tip {k}: tcp-X in-plane {:?} normal {:.4}; axis miss in-plane {:?}",
                    inplane(tcp),
                    n.dot(&tcp),
                    miss
                );
                tips.push(p);
            }
        }
        if tips.len() >= 4 {
            let fp = fourpoint::solve(&tips, &FourPointConfig::default()).unwrap();
            let d = fp.fixed_point - x_true;
            println!(
                "  fourpoint: X err in-plane {:?} |{:.4}| normal {:.4}; tcp err {:?}",
                inplane(d),
                inplane(d).norm(),
                n.dot(&d),
                fp.tcp - rod.tip_e
            );
        }
    }
}
