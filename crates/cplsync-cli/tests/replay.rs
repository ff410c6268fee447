//! `cplsync replay`: the JSON lines (one per update, every one certified), the schedule (loop
//! closures and odometry, or `--every K`), the final poses equal to the batch solve's, and bad
//! input (exit 2, nothing written).

mod common;

use std::fs;

use common::{data, run, stderr, tmpdir};

fn lines(path: &std::path::Path) -> Vec<serde_json::Value> {
    fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn replay_certifies_every_update_and_ends_at_the_batch_optimum() {
    let dir = tmpdir("replay-city");
    let city = dir.join("city.g2o");
    let out = run(&[&"simulate", &"city", &"--poses", &"300", &"--grid", &"8", &"-o", &city]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report = dir.join("r.jsonl");
    let final_poses = dir.join("final.g2o");
    let out = run(&[&"replay", &city, &"--report", &report, &"-o", &final_poses, &"--compare-batch", &"--threads", &"1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stderr(&out);
    let updates = lines(&report);
    assert!(updates.len() > 20, "{}", updates.len());
    assert!(text.contains(&format!("{} updates ({} certified, ", updates.len(), updates.len())), "{text}");
    for (k, u) in updates.iter().enumerate() {
        assert_eq!(u["update"], k);
        assert_eq!(u["certified"], true, "{u}");
        assert!(["loop_closure", "odometry", "final"].contains(&u["trigger"].as_str().unwrap()), "{u}");
        assert!(u["cpu_seconds"].as_f64().unwrap() >= 0.0 && u["timings"]["optimize"].as_f64().is_some());
    }
    // Poses and edges grow; the last update has the whole graph.
    assert!(updates.windows(2).all(|w| w[0]["poses"].as_u64() <= w[1]["poses"].as_u64()));
    assert_eq!(updates.last().unwrap()["poses"], 300);
    // The batch solve agrees; the written poses have its objective.
    let rel: f64 = text.split("relative difference ").nth(1).unwrap().split(')').next().unwrap().parse().unwrap();
    assert!(rel < 1e-9, "{text}");
    let out = run(&[&"certify", &city, &final_poses]);
    assert!(out.status.success() && stderr(&out).contains("CERTIFIED"), "{}", stderr(&out));

    // --every K: an update after every K edges (and a final one).
    let every = dir.join("every.jsonl");
    let out = run(&[&"replay", &city, &"--every", &"50", &"--report", &every, &"--threads", &"1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let updates = lines(&every);
    let edges: Vec<u64> = updates.iter().map(|u| u["edges"].as_u64().unwrap()).collect();
    let steps: Vec<u64> = std::iter::once(edges[0]).chain(edges.windows(2).map(|w| w[1] - w[0])).collect();
    for (u, step) in updates.iter().zip(&steps) {
        match u["trigger"].as_str().unwrap() {
            // A pose brings its edges at once: at least K since the last update, a few more at most.
            "every" => assert!((50..60).contains(step), "{step} edges between updates"),
            "final" => assert!(*step < 60, "{step}"),
            other => panic!("trigger {other} with --every"),
        }
    }
    assert!(updates.len() >= 5);
}

#[test]
fn replay_feeds_landmarks_and_ends_at_the_batch_optimum() {
    // An odometry chain whose loops close only through landmarks seen again (victoriaPark's and
    // cityTrees10000's kind; both replay certified at every update, README).
    let dir = tmpdir("replay-landmarks");
    let chain = dir.join("chain.g2o");
    let out = run(&[&"simulate", &"city", &"--poses", &"400", &"--grid", &"8", &"--loop-prob", &"0", &"--landmarks", &"15", &"-o", &chain]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report = dir.join("r.jsonl");
    let final_poses = dir.join("final.g2o");
    let out = run(&[&"replay", &chain, &"--report", &report, &"-o", &final_poses, &"--compare-batch", &"--threads", &"1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let updates = lines(&report);
    assert!(updates.iter().all(|u| u["certified"] == true), "{}", updates.len());
    assert!(updates.iter().filter(|u| u["trigger"] == "loop_closure").count() >= 10, "{}", updates.len());
    let text = stderr(&out);
    let rel: f64 = text.split("relative difference ").nth(1).unwrap().split(')').next().unwrap().parse().unwrap();
    assert!(rel < 1e-9, "{text}");
    // The output has the input's landmark records and certifies with its landmarks.
    let input = fs::read_to_string(&chain).unwrap();
    let written = fs::read_to_string(&final_poses).unwrap();
    let count = |text: &str, record: &str| text.lines().filter(|l| l.starts_with(record)).count();
    assert_eq!(count(&written, "VERTEX_XY"), 15);
    assert_eq!(count(&written, "LANDMARK2"), count(&input, "LANDMARK2"));
    let out = run(&[&"certify", &chain, &final_poses]);
    assert!(out.status.success() && stderr(&out).contains("CERTIFIED"), "{}", stderr(&out));
}

#[test]
fn replay_refuses_what_it_cannot_feed() {
    let dir = tmpdir("replay-bad");
    let report = dir.join("r.jsonl");
    let out = run(&[&"replay", &data("intel.g2o"), &"--every", &"0", &"--report", &report]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(!report.exists());
}
