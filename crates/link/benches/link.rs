//! Benchmarks of the link's hot paths: encoding one setpoint frame (alone and with the write to
//! a pty), and decoding a stream of mixed telemetry.

use std::hint::black_box;
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use quadd_dynamics::Params;
use quadd_link::command::encode_setpoint;
use quadd_link::dialect::{
    ALTITUDE_DATA, ATTITUDE_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA, LOCAL_POSITION_NED_DATA,
    SCALED_PRESSURE_DATA, SYS_STATUS_DATA,
};
use quadd_link::serial::{self, Xfer};
use quadd_link::{Decoder, Encoder, MavMessage, Normalization, Setpoint};
use serialport::{SerialPort, TTYPort};

fn setpoint(i: u64) -> MavMessage {
    let n = Normalization::from_params(&Params::default());
    encode_setpoint(
        &Setpoint::Torque {
            u_n: 7.848,
            moments_nm: Vector3::new(0.01 * (i % 7) as f64, -0.02, 0.003),
        },
        &n,
        1,
        1,
        i as f64 * 5e-3,
    )
}

fn encode(c: &mut Criterion) {
    let mut enc = Encoder::new(1, 191, None);
    let n = Normalization::from_params(&Params::default());
    let mut i = 0u64;
    c.bench_function("encode_setpoint_frame", |b| {
        b.iter(|| {
            i += 1;
            let msg = encode_setpoint(
                &Setpoint::Torque {
                    u_n: 7.848,
                    moments_nm: Vector3::new(0.01, -0.02, black_box(0.003)),
                },
                &n,
                1,
                1,
                i as f64 * 5e-3,
            );
            black_box(enc.encode(&msg).len())
        });
    });

    // Encode + write(2) into a pty whose other end a thread drains.
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().expect("pty name");
    drop(slave);
    let port = serial::open(std::path::Path::new(&path), 115_200, false).expect("open pty");
    serial::set_nonblocking(master.as_raw_fd()).expect("nonblocking");
    let stop = Arc::new(AtomicBool::new(false));
    let drainer = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let fd = master.as_raw_fd();
            let mut buf = [0u8; 16384];
            while !stop.load(Ordering::Relaxed) {
                let _ = serial::poll([(fd, false)], Duration::from_millis(10));
                while let Xfer::Bytes(_) = serial::read(fd, &mut buf) {}
            }
            drop(master);
        })
    };
    let fd = port.as_raw_fd();
    let mut full = 0u64;
    // Time only encode + write calls that succeed; when the pty is full (the drainer is
    // behind), wait for room outside the timed region and try again.
    c.bench_function("encode_and_write_setpoint_frame_pty", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                i += 1;
                loop {
                    let t0 = Instant::now();
                    let msg = setpoint(i);
                    let bytes = enc.encode(&msg);
                    let r = serial::write(fd, bytes);
                    let dt = t0.elapsed();
                    if let Xfer::Bytes(n) = r {
                        black_box(n);
                        total += dt;
                        break;
                    }
                    full += 1;
                    let _ = serial::poll([(fd, true)], Duration::from_millis(10));
                }
            }
            total
        });
    });
    eprintln!("encode_and_write: the pty was full {full} times (retried, not timed)");
    stop.store(true, Ordering::Relaxed);
    let _ = drainer.join();
}

fn telemetry_stream() -> Vec<u8> {
    let mut enc = Encoder::new(1, 1, None);
    let mut out = Vec::new();
    let mut k = 0u32;
    while out.len() < 1 << 20 {
        k += 1;
        let t = k * 10;
        let f = k as f32 * 1e-3;
        let msgs = [
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: t,
                roll: f,
                pitch: -f,
                yaw: 1.0 + f,
                rollspeed: 0.1,
                pitchspeed: -0.2,
                yawspeed: 0.3,
            }),
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: u64::from(t) * 1000,
                xacc: 0.1 + f,
                yacc: -0.1,
                zacc: -9.8,
                xgyro: 0.01,
                ygyro: 0.02,
                zgyro: f,
                xmag: 0.3,
                ymag: 0.01,
                zmag: 0.35,
                abs_pressure: 1013.0,
                pressure_alt: 1.0 + f,
                temperature: 25.0,
                ..Default::default()
            }),
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t,
                x: f,
                y: 2.0 * f,
                z: -1.5,
                vx: 0.1,
                vy: 0.2,
                vz: -0.01,
            }),
            MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                time_boot_ms: t,
                press_abs: 1013.0 - f,
                press_diff: 0.1,
                temperature: 2500,
                temperature_press_diff: 0,
            }),
            MavMessage::ALTITUDE(ALTITUDE_DATA {
                time_usec: u64::from(t) * 1000,
                altitude_monotonic: 1.0 + f,
                altitude_amsl: 100.0 + f,
                altitude_local: 1.5,
                altitude_relative: 1.5,
                altitude_terrain: 1.5,
                bottom_clearance: -1.0,
            }),
        ];
        for m in &msgs {
            out.extend_from_slice(enc.encode(m));
        }
        if k.is_multiple_of(100) {
            out.extend_from_slice(enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
            out.extend_from_slice(enc.encode(&MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                voltage_battery: 12_000,
                current_battery: 500,
                battery_remaining: 90,
                ..Default::default()
            })));
        }
    }
    out
}

fn decode(c: &mut Criterion) {
    let stream = telemetry_stream();
    let mut g = c.benchmark_group("decode_mixed_telemetry");
    g.throughput(Throughput::Bytes(stream.len() as u64));
    g.bench_function("1MiB_in_4KiB_reads", |b| {
        b.iter(|| {
            let mut dec = Decoder::default();
            let mut frames = 0u64;
            for chunk in stream.chunks(4096) {
                dec.push(chunk);
                while let Some(f) = dec.next_frame() {
                    black_box(&f);
                    frames += 1;
                }
            }
            assert_eq!(dec.stats().errors(), 0);
            frames
        });
    });
    g.finish();
}

criterion_group!(benches, encode, decode);
criterion_main!(benches);
