//! Issue 12, item 1: where outputs go. Regular files are replaced atomically in the directory of
//! the resolved path (symbolic links kept, permissions kept); devices and FIFOs are written in
//! place (`/dev/null` stays a device, ENOSPC on `/dev/full` is reported); `-` and `/dev/stdout`
//! are standard output; two options naming one file are a usage error; SIGINT and SIGTERM leave
//! no temporary files. The device, FIFO and standard-output cases run as the current user and,
//! when that is root (as in CI), also as the unprivileged user 65534 through `setpriv`, which
//! must then be installed (its absence fails the tests).

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_cplsync");

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

/// A fresh directory that every user may write to (the unprivileged runs write into it).
fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-outputs-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
    d
}

fn entries(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect()
}

/// Names in `dir` of temporary files of the atomic writer.
fn temporaries(dir: &Path) -> Vec<String> {
    entries(dir).into_iter().filter(|n| n.contains(".tmp-") || n.contains(".check-")).collect()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Who runs the binary.
#[derive(Clone, Copy, Debug)]
enum User {
    /// The user running the tests.
    Current,
    /// uid/gid 65534 without supplementary groups, through setpriv (only when running as root).
    Nobody,
}

/// The users every device/FIFO/stdout case runs as: the current one, and when that is root
/// also the unprivileged one. Fails (does not skip) when root lacks setpriv.
fn users() -> Vec<User> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return vec![User::Current];
    }
    let setpriv = Command::new("setpriv").arg("--version").output();
    assert!(
        setpriv.as_ref().is_ok_and(|o| o.status.success()),
        "setpriv is required to run these tests as an unprivileged user (util-linux): {setpriv:?}"
    );
    vec![User::Current, User::Nobody]
}

/// `cplsync ARGS` as `user`.
fn cplsync(user: User) -> Command {
    match user {
        User::Current => Command::new(BIN),
        User::Nobody => {
            let mut c = Command::new("setpriv");
            c.args(["--reuid=65534", "--regid=65534", "--clear-groups", BIN]);
            c
        }
    }
}

/// The g2o output of `solve MIT.g2o` (the runs are deterministic), for comparisons.
fn reference_output() -> &'static [u8] {
    static OUT: OnceLock<Vec<u8>> = OnceLock::new();
    OUT.get_or_init(|| {
        let dir = tmpdir("reference");
        let out = dir.join("MIT.out.g2o");
        let res = Command::new(BIN).arg("solve").arg(data("MIT.g2o")).arg("-o").arg(&out).output().unwrap();
        assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
        let bytes = std::fs::read(&out).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        bytes
    })
}

#[test]
fn dev_null_stays_a_device_and_takes_every_output() {
    for user in users() {
        let res = cplsync(user)
            .arg("solve")
            .arg(data("MIT.g2o"))
            .args(["-o", "/dev/null", "--report", "/dev/null"])
            .output()
            .unwrap();
        assert_eq!(res.status.code(), Some(0), "{user:?}: {}", stderr(&res));
        let meta = std::fs::metadata("/dev/null").unwrap();
        assert!(meta.file_type().is_char_device(), "{user:?}: /dev/null is no longer a device");
        assert_eq!(meta.permissions().mode() & 0o777, 0o666, "{user:?}");
        let res = cplsync(user).args(["simulate", "city", "--poses", "50", "-o", "/dev/null", "--truth", "/dev/null"]).output().unwrap();
        assert_eq!(res.status.code(), Some(0), "{user:?}: {}", stderr(&res));
        assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
    }
    assert!(temporaries(Path::new("/dev")).is_empty(), "{:?}", temporaries(Path::new("/dev")));
}

#[test]
fn dev_full_reports_enospc_naming_the_path_with_exit_2() {
    for user in users() {
        for flag in ["-o", "--report"] {
            let res = cplsync(user).arg("solve").arg(data("MIT.g2o")).args([flag, "/dev/full"]).output().unwrap();
            let err = stderr(&res);
            assert_eq!(res.status.code(), Some(2), "{user:?} {flag}: {err}");
            assert!(
                err.contains("cplsync: error: /dev/full: No space left on device"),
                "{user:?} {flag}: {err}"
            );
            assert!(std::fs::metadata("/dev/full").unwrap().file_type().is_char_device());
        }
    }
    assert!(temporaries(Path::new("/dev")).is_empty());
}

/// `mkfifo PATH` with mode 0666 (whoever runs the binary may write to it).
fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: a valid C string.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o666) }, 0, "mkfifo {}", path.display());
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o666)).unwrap();
}

#[test]
fn a_fifo_is_written_in_place_for_a_reader() {
    for user in users() {
        let dir = tmpdir(&format!("fifo-{user:?}"));
        let fifo = dir.join("out.g2o");
        mkfifo(&fifo);
        // The reader opens the FIFO (blocking until the solver opens it for writing) and reads
        // to the end. Should the solver never open it (replacing it instead), the reader stays
        // blocked: it is left behind and the test fails on the timeout.
        let (sender, received) = std::sync::mpsc::channel();
        {
            let fifo = fifo.clone();
            std::thread::spawn(move || {
                let mut bytes = Vec::new();
                std::fs::File::open(&fifo).unwrap().read_to_end(&mut bytes).unwrap();
                let _ = sender.send(bytes);
            });
        }
        let res = cplsync(user).arg("solve").arg(data("MIT.g2o")).arg("-o").arg(&fifo).output().unwrap();
        assert_eq!(res.status.code(), Some(0), "{user:?}: {}", stderr(&res));
        let read = received.recv_timeout(Duration::from_secs(20)).expect("the reader got no writer");
        assert_eq!(read, reference_output(), "{user:?}: the reader got other bytes");
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(), "{user:?}: the FIFO was replaced");
        assert_eq!(entries(&dir), BTreeSet::from(["out.g2o".to_string()]), "{user:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn dash_and_dev_stdout_write_to_standard_output() {
    for user in users() {
        // --report /dev/stdout: the JSON report on stdout (a pipe created by the test, as root).
        let res = cplsync(user).arg("solve").arg(data("MIT.g2o")).args(["--report", "/dev/stdout"]).output().unwrap();
        assert_eq!(res.status.code(), Some(0), "{user:?}: {}", stderr(&res));
        let json: serde_json::Value = serde_json::from_slice(&res.stdout).expect("the report on stdout");
        assert_eq!(json["certified"], true, "{user:?}");
        // --report -: the same.
        let res = cplsync(user).arg("solve").arg(data("MIT.g2o")).args(["--report", "-"]).output().unwrap();
        assert_eq!(res.status.code(), Some(0), "{user:?}: {}", stderr(&res));
        assert_eq!(serde_json::from_slice::<serde_json::Value>(&res.stdout).unwrap()["n"], 808);
        // -o -: the poses file, byte for byte what -o FILE writes.
        let res = cplsync(user).arg("solve").arg(data("MIT.g2o")).args(["-o", "-"]).output().unwrap();
        assert_eq!(res.status.code(), Some(0), "{user:?}: {}", stderr(&res));
        assert_eq!(res.stdout, reference_output(), "{user:?}");
        // simulate -o - | solve -
        let sim = cplsync(user).args(["simulate", "city", "--poses", "60", "-o", "-"]).output().unwrap();
        assert_eq!(sim.status.code(), Some(0), "{user:?}: {}", stderr(&sim));
        let mut solve = cplsync(user).args(["solve", "-"]).stdin(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        std::io::Write::write_all(&mut solve.stdin.take().unwrap(), &sim.stdout).unwrap();
        let res = solve.wait_with_output().unwrap();
        assert!(res.status.code() == Some(0) && stderr(&res).contains("n = 60"), "{user:?}: {}", stderr(&res));
    }
}

#[test]
fn a_symbolic_link_is_kept_and_its_target_written() {
    let dir = tmpdir("symlink");
    std::fs::create_dir(dir.join("real")).unwrap();
    let target = dir.join("real").join("solution.g2o");
    std::fs::write(&target, "old\n").unwrap();
    std::os::unix::fs::symlink("real/solution.g2o", dir.join("link.g2o")).unwrap();
    let report = dir.join("real").join("report.json");
    std::os::unix::fs::symlink(&report, dir.join("report-link.json")).unwrap(); // dangling
    let res = Command::new(BIN)
        .arg("solve")
        .arg(data("MIT.g2o"))
        .arg("-o")
        .arg(dir.join("link.g2o"))
        .arg("--report")
        .arg(dir.join("report-link.json"))
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    for link in ["link.g2o", "report-link.json"] {
        assert!(std::fs::symlink_metadata(dir.join(link)).unwrap().file_type().is_symlink(), "{link} replaced");
    }
    assert_eq!(std::fs::read_link(dir.join("link.g2o")).unwrap(), Path::new("real/solution.g2o"));
    assert_eq!(std::fs::read(&target).unwrap(), reference_output());
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["certified"], true);
    assert_eq!(entries(&dir), BTreeSet::from(["link.g2o", "real", "report-link.json"].map(String::from)));
    assert_eq!(entries(&dir.join("real")), BTreeSet::from(["report.json", "solution.g2o"].map(String::from)));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn replaced_files_keep_their_permissions() {
    let dir = tmpdir("mode");
    let (out, report) = (dir.join("out.g2o"), dir.join("report.json"));
    for (path, mode) in [(&out, 0o640), (&report, 0o600)] {
        std::fs::write(path, "old\n").unwrap();
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
    }
    let res = Command::new(BIN).arg("solve").arg(data("MIT.g2o")).arg("-o").arg(&out).arg("--report").arg(&report).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert_eq!(std::fs::read(&out).unwrap(), reference_output());
    for (path, mode) in [(&out, 0o640), (&report, 0o600)] {
        assert_eq!(std::fs::metadata(path).unwrap().permissions().mode() & 0o7777, mode, "{}", path.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_options_naming_one_file_are_a_usage_error_before_any_work() {
    let dir = tmpdir("same");
    let existing = dir.join("existing.json");
    std::fs::write(&existing, "precious\n").unwrap();
    std::os::unix::fs::symlink(&existing, dir.join("link.json")).unwrap();
    let name = |p: &str| dir.join(p).display().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["-o".into(), name("x.g2o"), "--report".into(), name("x.g2o")], "-o and --report both name"),
        (vec!["-o".into(), name("x.g2o"), "--report".into(), format!("{}/./x.g2o", dir.display())], "are the same file"),
        (vec!["-o".into(), name("link.json"), "--report".into(), name("existing.json")], "are the same file"),
        (vec!["--report".into(), name("p.svg"), "--plot".into(), name("p.svg")], "--report and --plot both name"),
        (vec!["-o".into(), "-".into(), "--report".into(), "/dev/stdout".into()], "are the same file"),
    ];
    for (args, needle) in cases {
        let clock = Instant::now();
        let res = Command::new(BIN).arg("solve").arg(data("intel.g2o")).args(&args).output().unwrap();
        let err = stderr(&res);
        assert_eq!(res.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle) && err.contains("give each output its own file"), "{args:?}: {err}");
        assert!(!err.contains("CERTIFIED") && clock.elapsed() < Duration::from_secs(5), "{args:?}: solved first");
    }
    let res = Command::new(BIN)
        .args(["simulate", "city", "--poses", "50", "-o"])
        .arg(dir.join("c.g2o"))
        .arg("--truth")
        .arg(dir.join("c.g2o"))
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains("-o and --truth both name"), "{}", stderr(&res));
    assert_eq!(entries(&dir), BTreeSet::from(["existing.json", "link.json"].map(String::from)));
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "precious\n");
    // Character devices are no conflict.
    let res = Command::new(BIN).arg("solve").arg(data("MIT.g2o")).args(["-o", "/dev/null", "--report", "/dev/null"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A simulated City of 200 000 poses (a solve of several seconds), kept in cargo's test
/// directory and written only if missing (written atomically, it is complete if it exists).
fn large_graph() -> &'static Path {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("city200k-seed0.g2o");
        if !path.exists() {
            let res = Command::new(BIN).args(["simulate", "city", "--poses", "200000", "--grid", "200", "-o"]).arg(&path).output().unwrap();
            assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
        }
        path
    })
}

/// Sends `signal` to `child`.
fn kill(child: &Child, signal: libc::c_int) {
    // SAFETY: kill has no memory effects; the child is ours and not yet reaped.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, signal) }, 0);
}

#[test]
fn sigint_during_a_solve_exits_130_promptly_leaving_nothing() {
    let dir = tmpdir("sigint");
    let mut child = Command::new(BIN)
        .arg("solve")
        .arg(large_graph())
        .arg("-v")
        .arg("-o")
        .arg(dir.join("out.g2o"))
        .arg("--report")
        .arg(dir.join("report.json"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first trust-region iteration (streamed by -v), then interrupt.
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let first = lines.by_ref().map(|l| l.unwrap()).find(|l| l.starts_with("    it "));
    assert!(first.is_some(), "the solve ended without an iteration line");
    kill(&child, libc::SIGINT);
    let clock = Instant::now();
    let status = child.wait().unwrap();
    let waited = clock.elapsed();
    assert_eq!(status.code(), Some(130), "{status:?}");
    assert!(waited < Duration::from_secs(2), "exit {waited:?} after SIGINT");
    assert!(entries(&dir).is_empty(), "left behind: {:?}", entries(&dir));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_during_a_write_exits_143_leaving_no_temporary_file() {
    let dir = tmpdir("sigterm");
    let out = dir.join("out.g2o");
    // simulate writes a 48 MB file after about a second of simulation: watch for its temporary
    // file and terminate the process while it is being written.
    let mut child = Command::new(BIN)
        .args(["simulate", "city", "--poses", "200000", "--grid", "200", "-o"])
        .arg(&out)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let seen = loop {
        if entries(&dir).iter().any(|n| n.starts_with(".out.g2o.tmp-")) {
            kill(&child, libc::SIGTERM);
            break true;
        }
        if child.try_wait().unwrap().is_some() || Instant::now() > deadline {
            break false;
        }
        std::thread::sleep(Duration::from_micros(200));
    };
    let status = child.wait().unwrap();
    assert!(seen, "never saw the temporary file ({status:?})");
    assert_eq!(status.code(), Some(143), "{status:?}");
    assert!(entries(&dir).is_empty(), "left behind: {:?}", entries(&dir));
    let _ = std::fs::remove_dir_all(&dir);
}
