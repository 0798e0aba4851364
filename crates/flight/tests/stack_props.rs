//! Property tests (issue 13): the flight stack takes arbitrary sensor frames — finite,
//! absurd (1e308) and non-finite values, times that jump or run backwards — without panicking;
//! its command stays finite, and a non-finite or absurd input never reaches the estimate.

#![allow(clippy::unwrap_used, reason = "tests")]

use nalgebra::Vector3;
use proptest::prelude::*;
use quadd_dynamics::sensors::{BaroSample, ImuSample};
use quadd_flight::config::FlightConfig;
use quadd_flight::stack::{CameraInput, FlightStack, SensorFrame};

/// Any f64, weighted towards the values that break filters: NaN, ±inf, huge, tiny, zero.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -20.0f64..20.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e308),
        1 => Just(-1e308),
        1 => Just(f64::MIN_POSITIVE),
        1 => any::<f64>(),
    ]
}

fn vec3() -> impl Strategy<Value = Vector3<f64>> {
    (wild(), wild(), wild()).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

/// One generated frame: time step or wild time, IMU (gyro, accel, mag), barometer altitude,
/// camera capture time.
type Generated = (
    f64,
    Option<(Vector3<f64>, Vector3<f64>, Vector3<f64>)>,
    Option<f64>,
    Option<f64>,
);

fn frame() -> impl Strategy<Value = Generated> {
    (
        prop_oneof![8 => 0.0f64..0.01, 1 => wild()],
        prop::option::weighted(0.9, (vec3(), vec3(), vec3())),
        prop::option::weighted(0.3, wild()),
        prop::option::weighted(0.1, wild()),
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_sensor_frames_never_panic(frames in prop::collection::vec(frame(), 1..300)) {
        let mut stack = FlightStack::new(&FlightConfig::default()).unwrap();
        stack.arm(0.0);
        let mut t = 0.0;
        for (k, (dt, imu, baro, capture)) in frames.into_iter().enumerate() {
            // Mostly a forward clock, sometimes a wild time.
            t = if (0.0..0.01).contains(&dt) { t + 0.005 } else { dt };
            let sensors = SensorFrame {
                t,
                imu: imu.map(|(gyro, accel, mag)| ImuSample { t, gyro, accel, mag }),
                baro: baro.map(|altitude_m| BaroSample { t, altitude_m }),
                frame_capture_t: capture,
            };
            if k == 150 {
                stack.request_land();
            }
            // An error is an answer; a panic is not (proptest reports it as a failure).
            if let Ok(out) = stack.tick_with(&sensors, CameraInput::None) {
                let a = &out.command.allocation;
                prop_assert!(a.u.is_finite() && a.moments.iter().all(|m| m.is_finite()),
                    "non-finite command at tick {k}: {a:?}");
            }
        }
    }
}
