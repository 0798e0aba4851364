//! Scratch: one landing with pad options from the command line (yaw vn ve rate seed).
use quadd_sim::scenario::{self, VisionOptions, VisionScenario};

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let mut o = VisionOptions::new(VisionScenario::Landing);
    o.config.pad_yaw_rad = a[0];
    o.config.pad_velocity_m_s = [a[1], a[2]];
    o.config.pad_yaw_rate_rad_s = a[3];
    o.seed = a[4] as u64;
    o.record_trace = false;
    let tr = scenario::run(&o).unwrap();
    let m = tr.metrics.unwrap();
    println!(
        "landed {} err {:?} yaw_err {:?} td {:?} phase {:?} detections {}/{}",
        m.landed,
        m.touchdown_error_m,
        m.touchdown_yaw_error_rad,
        m.touchdown.map(|t| (t.t, t.speed)),
        m.final_phase,
        m.detections,
        m.frames
    );
    for t in &m.transitions {
        print!("{:.1}:{} ", t.t, t.to.name());
    }
    println!();
}
