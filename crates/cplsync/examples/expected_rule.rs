use cplsync::{io::read_graph, objective::minorant, Options};
fn inv3(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 { for j in 0..3 {
        let (a, b) = ((j + 1) % 3, (j + 2) % 3);
        let (c, d) = ((i + 1) % 3, (i + 2) % 3);
        r[i][j] = (m[a][c] * m[b][d] - m[a][d] * m[b][c]) / det;
    }}
    r
}
fn main() {
    for path in std::env::args().skip(1) {
        let (graph, _) = read_graph(path.as_ref()).unwrap();
        let res: Vec<(f64, f64)> = graph.edges().iter().map(|e| {
            let s = inv3(cplsync::model::chi2::information_matrix(e));
            (s[0][0] + s[1][1], s[2][2])
        }).collect();
        let w = minorant::weights(&graph, minorant::MinorantRule::Adapted, Some(&res));
        let g = minorant::minorant_graph(&graph, &w).unwrap();
        let s = cplsync::solver::solve(&g, &Options::default()).unwrap();
        let ws = minorant::weights(&graph, minorant::MinorantRule::Scaled, None);
        let gs = minorant::minorant_graph(&graph, &ws).unwrap();
        let ss = cplsync::solver::solve(&gs, &Options::default()).unwrap();
        println!("{path}: expected-rule bound {:.6} (certified {}) scaled {:.6}", s.report.dual_bound, s.report.certified, ss.report.dual_bound);
    }
}
