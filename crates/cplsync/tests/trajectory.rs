//! Trajectory export (`io::trajectory`): exact round trips of TUM, KITTI and CSV, hand-computed
//! quaternions and matrices, and the timestamps file's errors.

use std::collections::HashMap;
use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI, TAU};

use cplsync::io::trajectory::{
    check_timestamps, parse_timestamps, read_trajectory, write_trajectory, yaw_quaternion, TrajectoryFormat,
};
use cplsync::{Error, Pose};

fn wrap(theta: f64) -> f64 {
    let t = theta.rem_euclid(TAU);
    if t > PI {
        t - TAU
    } else {
        t
    }
}

fn write(poses: &[(u64, Pose)], times: Option<&HashMap<u64, f64>>, format: TrajectoryFormat) -> String {
    let mut out = Vec::new();
    write_trajectory(poses, times, format, &mut out).unwrap();
    String::from_utf8(out).unwrap()
}

/// Poses in shuffled id order, with awkward numbers (long mantissas, tiny and huge values,
/// angles at and beyond +-pi).
fn poses() -> Vec<(u64, Pose)> {
    let mut v = vec![
        (7, Pose { x: 0.1 + 0.2, y: -1.0 / 3.0, theta: 3.0 }),
        (0, Pose { x: 0.0, y: 0.0, theta: 0.0 }),
        (3, Pose { x: 1e-300, y: -2.5e17, theta: PI }),
        (12, Pose { x: 123456.789012345, y: 5e-7, theta: -PI }),
        (5, Pose { x: -0.0, y: 42.0, theta: -FRAC_PI_2 }),
        (9, Pose { x: 1.0, y: 2.0, theta: 4.0 }),
        (u64::MAX, Pose { x: 3.0, y: 4.0, theta: -3.1 }),
    ];
    // Pseudo-random poses.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for k in 0..200 {
        v.push((1000 + 3 * k, Pose { x: 200.0 * next() - 100.0, y: 1e4 * next(), theta: 2.0 * PI * next() - PI }));
    }
    v
}

fn sorted(poses: &[(u64, Pose)]) -> Vec<(u64, Pose)> {
    let mut v = poses.to_vec();
    v.sort_by_key(|p| p.0);
    v
}

fn assert_same_pose(id: u64, got: &Pose, want: &Pose, exact_theta: bool) {
    assert_eq!(got.x.to_bits(), want.x.to_bits(), "pose {id}: x");
    assert_eq!(got.y.to_bits(), want.y.to_bits(), "pose {id}: y");
    if exact_theta {
        assert_eq!(got.theta.to_bits(), want.theta.to_bits(), "pose {id}: theta");
    } else {
        let d = wrap(got.theta - want.theta).abs();
        assert!(d <= 1e-15, "pose {id}: theta {} against {} (difference {d:e})", got.theta, want.theta);
    }
}

#[test]
fn tum_round_trip_with_and_without_timestamps() {
    let poses = poses();
    let want = sorted(&poses);
    // Without timestamps the time is the id.
    let text = write(&poses, None, TrajectoryFormat::Tum);
    assert_eq!(text.lines().count(), poses.len());
    let back = read_trajectory(text.as_bytes(), "t.tum", TrajectoryFormat::Tum).unwrap();
    for ((id, p), (t, q)) in want.iter().zip(&back) {
        assert_eq!(*t, *id as f64);
        assert_same_pose(*id, q, p, false);
    }
    // The largest id is written as an integer, not rounded through f64.
    assert!(text.lines().last().unwrap().starts_with("18446744073709551615 "));
    // With timestamps.
    let times: HashMap<u64, f64> = poses.iter().map(|&(id, _)| (id, 1.3e9 + (id % 1000) as f64 / 7.0)).collect();
    let text = write(&poses, Some(&times), TrajectoryFormat::Tum);
    let back = read_trajectory(text.as_bytes(), "t.tum", TrajectoryFormat::Tum).unwrap();
    assert_eq!(back.len(), want.len());
    for ((id, p), (t, q)) in want.iter().zip(&back) {
        assert_eq!(t.to_bits(), times[id].to_bits(), "pose {id}: time");
        assert_same_pose(*id, q, p, false);
    }
}

#[test]
fn kitti_round_trip() {
    let poses = poses();
    let want = sorted(&poses);
    let text = write(&poses, None, TrajectoryFormat::Kitti);
    let back = read_trajectory(text.as_bytes(), "t.kitti", TrajectoryFormat::Kitti).unwrap();
    assert_eq!(back.len(), want.len());
    for (k, ((id, p), (t, q))) in want.iter().zip(&back).enumerate() {
        assert_eq!(*t, k as f64);
        assert_same_pose(*id, q, p, false);
    }
}

#[test]
fn csv_round_trip_is_bit_exact() {
    let poses = poses();
    let want = sorted(&poses);
    let text = write(&poses, None, TrajectoryFormat::Csv);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("id,timestamp,x,y,theta"));
    assert_eq!(lines.next(), Some("0,,0,0,0"), "no timestamps: the field is empty");
    let back = read_trajectory(text.as_bytes(), "t.csv", TrajectoryFormat::Csv).unwrap();
    for ((id, p), (t, q)) in want.iter().zip(&back) {
        assert_eq!(*t, *id as f64);
        assert_same_pose(*id, q, p, true);
    }
    let times: HashMap<u64, f64> = poses.iter().map(|&(id, _)| (id, -0.1 * id as f64)).collect();
    let text = write(&poses, Some(&times), TrajectoryFormat::Csv);
    let back = read_trajectory(text.as_bytes(), "t.csv", TrajectoryFormat::Csv).unwrap();
    for ((id, p), (t, q)) in want.iter().zip(&back) {
        assert_eq!(t.to_bits(), times[id].to_bits());
        assert_same_pose(*id, q, p, true);
    }
}

#[test]
fn tum_quaternions_by_hand() {
    // (theta, qz, qw) with qz = sin(theta/2), qw = cos(theta/2).
    let cases = [
        (0.0, 0.0, 1.0),
        (FRAC_PI_2, FRAC_1_SQRT_2, FRAC_1_SQRT_2),
        (-FRAC_PI_2, -FRAC_1_SQRT_2, FRAC_1_SQRT_2),
        (PI, 1.0, 0.0),
        (3.0, 0.997_494_986_604_054_4, 0.070_737_201_667_702_9),
    ];
    for (k, &(theta, qz, qw)) in cases.iter().enumerate() {
        let (z, w) = yaw_quaternion(theta);
        assert!((z - qz).abs() <= 2e-16 && (w - qw).abs() <= 2e-16, "theta {theta}: ({z}, {w})");
        let text = write(&[(k as u64, Pose { x: 1.5, y: -2.0, theta })], None, TrajectoryFormat::Tum);
        let f: Vec<f64> = text.split_whitespace().map(|s| s.parse().unwrap()).collect();
        assert_eq!(f.len(), 8, "{text}");
        assert_eq!(&f[..6], &[k as f64, 1.5, -2.0, 0.0, 0.0, 0.0], "{text}");
        assert!((f[6] - qz).abs() <= 2e-16 && (f[7] - qw).abs() <= 2e-16, "theta {theta}: {text}");
        assert!((f[6] * f[6] + f[7] * f[7] - 1.0).abs() <= 4e-16);
    }
    // theta = 0 is written exactly.
    assert_eq!(write(&[(4, Pose::IDENTITY)], None, TrajectoryFormat::Tum), "4 0 0 0 0 0 0 1\n");
    // Outside (-pi, pi] the quaternion is taken with qw >= 0 (the same rotation).
    let (z, w) = yaw_quaternion(4.0);
    let (z2, w2) = yaw_quaternion(4.0 - TAU);
    assert!(w >= 0.0 && (z - z2).abs() < 1e-15 && (w - w2).abs() < 1e-15);
}

#[test]
fn kitti_matrix_by_hand() {
    // theta = pi/6: c = sqrt(3)/2, s = 1/2.
    let pose = Pose { x: 2.5, y: -1.25, theta: PI / 6.0 };
    let text = write(&[(0, pose)], None, TrajectoryFormat::Kitti);
    let f: Vec<f64> = text.split_whitespace().map(|s| s.parse().unwrap()).collect();
    let (c, s) = (3f64.sqrt() / 2.0, 0.5);
    let want = [c, -s, 0.0, 2.5, s, c, 0.0, -1.25, 0.0, 0.0, 1.0, 0.0];
    assert_eq!(f.len(), 12, "{text}");
    for (k, (a, b)) in f.iter().zip(&want).enumerate() {
        assert!((a - b).abs() <= 2e-16, "entry {k}: {a} against {b}");
    }
    // The identity is written exactly, without `-0`.
    assert_eq!(write(&[(3, Pose::IDENTITY)], None, TrajectoryFormat::Kitti), "1 0 0 0 0 1 0 0 0 0 1 0\n");
}

#[test]
fn timestamps_are_rejected_with_kitti() {
    let times: HashMap<u64, f64> = [(0, 1.0)].into_iter().collect();
    let mut out = Vec::new();
    match write_trajectory(&[(0, Pose::IDENTITY)], Some(&times), TrajectoryFormat::Kitti, &mut out) {
        Err(e @ Error::InvalidOptions(_)) => assert!(e.to_string().contains("no time column"), "{e}"),
        other => panic!("{other:?}"),
    }
    assert!(out.is_empty());
}

#[test]
fn timestamps_file_parses_and_names_bad_lines() {
    let text = "\u{feff}# id time\n\n3 1305031102.175304\r\n  7\t-2.5  \n# comment\n100 0\n";
    let times = parse_timestamps(text.as_bytes(), "t.tsv").unwrap();
    assert_eq!(times.len(), 3);
    assert_eq!(times[&3], 1305031102.175304);
    assert_eq!(times[&7], -2.5);
    assert_eq!(times[&100], 0.0);
    let cases = [
        ("0 1\n1\n", 2, "expected 2 fields"),
        ("0 1\n1 2 3\n", 2, "expected 2 fields"),
        ("-1 1\n", 1, "not a non-negative integer"),
        ("x 1\n", 1, "not a non-negative integer"),
        ("0 1\n\n1 abc\n", 3, "not a number"),
        ("0 NaN\n", 1, "not finite"),
        ("0 inf\n", 1, "not finite"),
        ("0 1\n# c\n1 2\n0 3\n", 4, "duplicate timestamp: pose 0 already has one on line 1"),
    ];
    for (text, line, message) in cases {
        match parse_timestamps(text.as_bytes(), "bad.tsv") {
            Err(e @ Error::Parse { .. }) => {
                let Error::Parse { source_name, line: l, message: m } = &e else { unreachable!() };
                assert_eq!((source_name.as_str(), *l), ("bad.tsv", line), "{text:?}: {m}");
                assert!(m.contains(message), "{text:?}: {m}");
                assert!(e.to_string().starts_with(&format!("bad.tsv:{line}: ")), "{e}");
            }
            other => panic!("{text:?}: {other:?}"),
        }
    }
}

#[test]
fn missing_timestamps_name_the_pose_and_the_file() {
    let poses = [(2, Pose::IDENTITY), (9, Pose::IDENTITY), (5, Pose::IDENTITY)];
    let times: HashMap<u64, f64> = [(2, 0.5), (77, 1.0)].into_iter().collect();
    let e = check_timestamps(&poses, &times, "stamps.tsv").unwrap_err();
    assert!(e.is_input_error());
    assert_eq!(e.to_string(), "stamps.tsv: no timestamp for pose 5 (and 1 other poses)");
    // Extra ids are fine.
    let all: HashMap<u64, f64> = [(2, 0.5), (5, 1.0), (9, 2.0), (77, 3.0)].into_iter().collect();
    check_timestamps(&poses, &all, "stamps.tsv").unwrap();
    // write_trajectory checks too, before writing anything.
    let mut out = Vec::new();
    let e = write_trajectory(&poses, Some(&times), TrajectoryFormat::Tum, &mut out).unwrap_err();
    assert!(e.to_string().contains("no timestamp for pose 5"), "{e}");
    assert!(out.is_empty());
}

#[test]
fn bad_poses_and_formats_are_errors() {
    let mut out = Vec::new();
    let e = write_trajectory(&[(1, Pose::IDENTITY), (1, Pose::IDENTITY)], None, TrajectoryFormat::Csv, &mut out).unwrap_err();
    assert!(e.to_string().contains("pose 1 appears twice"), "{e}");
    let e = write_trajectory(&[(1, Pose { x: f64::NAN, y: 0.0, theta: 0.0 })], None, TrajectoryFormat::Tum, &mut out).unwrap_err();
    assert!(e.to_string().contains("pose 1 is not finite"), "{e}");
    assert!(out.is_empty());
    assert_eq!("TUM".parse::<TrajectoryFormat>().unwrap(), TrajectoryFormat::Tum);
    assert_eq!(TrajectoryFormat::parse("kitti").unwrap(), TrajectoryFormat::Kitti);
    let e = TrajectoryFormat::parse("euroc").unwrap_err();
    assert!(e.is_input_error());
    assert!(e.to_string().contains("`euroc`") && e.to_string().contains("tum, kitti, csv"), "{e}");
    // Reading: wrong field counts and headers name the line.
    for (text, format, line) in [
        ("0 0 0 0 0 0 1\n", TrajectoryFormat::Tum, 1),
        ("# c\n1 0 0 0 0 1 0 0 0 0 1\n", TrajectoryFormat::Kitti, 2),
        ("id,x,y\n", TrajectoryFormat::Csv, 1),
        ("id,timestamp,x,y,theta\n1,,0,0\n", TrajectoryFormat::Csv, 2),
        ("id,timestamp,x,y,theta\n1,,0,0,nan\n", TrajectoryFormat::Csv, 2),
    ] {
        match read_trajectory(text.as_bytes(), "r", format) {
            Err(Error::Parse { line: l, .. }) => assert_eq!(l, line, "{text:?}"),
            other => panic!("{text:?}: {other:?}"),
        }
    }
}
