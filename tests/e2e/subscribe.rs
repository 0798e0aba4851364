//! Another iceoryx2 node subscribes to `quadd/<instance>/estimate/state` of a running
//! `quadd --sim --realtime` and receives the states it logs.

use std::process::Stdio;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use quadd_log::topics::StateSample;

use crate::support::{TempDir, instance, json_of, quadd, read_mcap, state_of};

#[test]
fn a_subscriber_in_another_node_receives_the_logged_estimates() {
    let dir = TempDir::new("sub");
    let inst = instance("sub");
    let child = quadd()
        .current_dir(&dir.0)
        .args([
            "--sim",
            "--realtime",
            "--scenario",
            "example2",
            "--duration",
            "2",
            "--log",
            "s.mcap",
            "--instance",
            &inst,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    set_log_level(LogLevel::Error);
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let name: ServiceName = format!("quadd/{inst}/estimate/state")
        .as_str()
        .try_into()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let service = loop {
        match node
            .service_builder(&name)
            .publish_subscribe::<StateSample>()
            .open()
        {
            Ok(s) => break s,
            Err(e) => {
                assert!(Instant::now() < deadline, "service never appeared: {e:?}");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    };
    let sub = service.subscriber_builder().create().unwrap();
    let mut received: Vec<StateSample> = Vec::new();
    let end = Instant::now() + Duration::from_secs(4);
    while Instant::now() < end {
        while let Some(s) = sub.receive().unwrap() {
            received.push(*s.payload());
        }
        if received.last().is_some_and(|s| s.t >= 2.0) {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Hundreds of samples arrived, in order, and each one is bit-identical to the logged one.
    assert!(received.len() > 300, "{}", received.len());
    let log = read_mcap(&dir.path("s.mcap"));
    let logged: Vec<(f64, [f64; 12])> = json_of(&log, "/estimate/state")
        .iter()
        .map(|v| (v["t"].as_f64().unwrap(), state_of(v)))
        .collect();
    for s in &received {
        let k = (s.t * 200.0).round() as usize;
        let (t, x) = logged[k];
        assert_eq!(t, s.t);
        assert_eq!(x, s.state, "t = {t}");
    }
    for w in received.windows(2) {
        assert!(w[1].t > w[0].t);
    }
}

#[test]
fn camera_frames_of_a_vision_run_arrive_in_shared_memory() {
    use quadd_log::topics::{CameraFrame, FRAME_HEIGHT, FRAME_WIDTH};
    let dir = TempDir::new("cam");
    let inst = instance("cam");
    let child = quadd()
        .current_dir(&dir.0)
        .args([
            "--sim",
            "--realtime",
            "--scenario",
            "hover",
            "--duration",
            "2",
            "--log",
            "c.mcap",
            "--instance",
            &inst,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    set_log_level(LogLevel::Error);
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let name: ServiceName = format!("quadd/{inst}/camera/image")
        .as_str()
        .try_into()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let service = loop {
        match node
            .service_builder(&name)
            .publish_subscribe::<CameraFrame>()
            .open()
        {
            Ok(s) => break s,
            Err(e) => {
                assert!(Instant::now() < deadline, "service never appeared: {e:?}");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    };
    let sub = service.subscriber_builder().create().unwrap();
    let (mut frames, mut last_index, mut lit) = (0u64, None, false);
    let end = Instant::now() + Duration::from_secs(4);
    while Instant::now() < end {
        while let Some(f) = sub.receive().unwrap() {
            // Read in place from shared memory.
            let f: &CameraFrame = f.payload();
            assert_eq!(
                (f.width as usize, f.height as usize),
                (FRAME_WIDTH, FRAME_HEIGHT)
            );
            assert!(last_index.is_none_or(|i| f.index > i));
            last_index = Some(f.index);
            lit |= f.pixels.iter().any(|p| *p > 0);
            frames += 1;
        }
        std::thread::sleep(Duration::from_millis(3));
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success() || out.status.code() == Some(1));
    // 2 s at 30 Hz: about 60 frames (the subscriber polls often enough to see most).
    assert!(frames >= 40, "{frames}");
    assert!(lit, "frames are all black");
}
