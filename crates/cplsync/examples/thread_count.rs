//! Solves a graph with one thread and prints how many threads the process has afterwards
//! (1: the library started none). `cargo run --release --example thread_count -- FILE`
fn main() {
    let path = std::env::args().nth(1).expect("file");
    let (g, _) = cplsync::io::read_graph(path.as_ref()).unwrap();
    let s = cplsync::solve(&g, &cplsync::Options { threads: Some(1), ..Default::default() }).unwrap();
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let threads = status.lines().find(|l| l.starts_with("Threads:")).unwrap_or("Threads: ?");
    println!("certified {} {threads}", s.report.certified);
}
