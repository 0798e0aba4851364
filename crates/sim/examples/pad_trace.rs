//! Scratch: one landing with pad options, printing truth vs estimate relative to the pad.
use quadd_dynamics::state;
use quadd_flight::stack::StackOutput;
use quadd_sim::scenario::{VisionOptions, VisionScenario};
use quadd_sim::session::{Flow, Observer};

#[derive(Default)]
struct Last(Option<StackOutput>);
impl Observer for Last {
    fn on_tick(&mut self, tick: &quadd_sim::session::Tick<'_>) -> Flow {
        self.0 = Some(*tick.out);
        Flow::Continue
    }
}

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
    let t_end = a[5];
    let mut s = o.session().unwrap();
    let mut obs = Last::default();
    let mut k = 0u64;
    loop {
        if s.tick(&mut obs).unwrap() == Flow::Stop {
            break;
        }
        k += 1;
        let w = s.world();
        let t = w.t();
        if k % 50 != 0 {
            continue;
        }
        if t > t_end {
            break;
        }
        let x = w.truth().x;
        let pose = w.pad_pose_at(t);
        let pv = w.pad_motion().velocity_at(t);
        let out = obs.0.unwrap();
        let e = out.estimate.state;
        println!(
            "{t:5.2} {:>10} m{} vis{} rel [{:+.2} {:+.2} {:+.2}] est [{:+.2} {:+.2} {:+.2}] vrel [{:+.2} {:+.2}] vest [{:+.2} {:+.2}] w [{:+.2} {:+.2}] psi {:+.2} padh {:?} tilt {:+.2} {:+.2}",
            out.mission.phase.name(),
            out.command.mode.number(),
            out.estimate.marker_visible as u8,
            x[0] - pose.north_m,
            x[1] - pose.east_m,
            x[2],
            e[0],
            e[1],
            e[2],
            x[3] - pv[0],
            x[4] - pv[1],
            e[3],
            e[4],
            out.estimate.pad_velocity_ne_m_s[0],
            out.estimate.pad_velocity_ne_m_s[1],
            x[state::PSI],
            out.estimate
                .pad_heading_rad
                .map(|h| (h * 100.0).round() / 100.0),
            x[state::PHI],
            x[state::THETA]
        );
    }
}
