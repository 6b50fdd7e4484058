//! What a fleet run writes (issue 13): one CSV per vehicle (`<name>-master.csv`,
//! `<name>-<slave id>.csv`), a CSV of every pair's centre distance (`<name>-pairs.csv`), and the
//! plots of all trajectories and every pair's distance over time (`<name>.svg` / `.png`).

use crate::fleet_runner::{FleetOutput, FleetScenario};
use crate::plot::{PlotError, fleet_plots};
use std::path::{Path, PathBuf};

/// A vehicle's ground truth after the command: (t after the command, x, y, heading rad,
/// speed m/s, engaged, speed command m/s, risk the gateway saw). The master has no gateway:
/// engaged 1, speed command its speed, risk 0.
type Row = (f64, f64, f64, f64, f64, bool, f64, f64);

/// Every vehicle's rows, the master first: (name, rows).
pub fn vehicle_rows(sc: &FleetScenario, out: &FleetOutput) -> Vec<(String, Vec<Row>)> {
    let t0 = sc.command_at_s;
    let after = |t: f64| t + 1e-9 >= t0;
    let mut v = Vec::with_capacity(out.lanes.len() + 1);
    if let Some(l) = out.lanes.first() {
        let rows = l
            .master
            .iter()
            .filter(|m| after(m.t))
            .map(|m| (m.t - t0, m.x, m.y, m.heading, m.speed, true, m.speed, 0.0))
            .collect();
        v.push(("master".to_owned(), rows));
    }
    for (id, l) in out.ids.iter().zip(&out.lanes) {
        let rows = l
            .plant
            .iter()
            .enumerate()
            .filter(|(_, p)| after(p.t))
            .map(|(i, p)| {
                let s = &p.state;
                let g = l.gateway.get(i);
                (
                    p.t - t0,
                    s.x,
                    s.y,
                    s.heading,
                    s.speed_mps,
                    g.is_some_and(|g| g.engaged),
                    g.map_or(0.0, |g| g.trace.speed_mps),
                    g.map_or(0.0, |g| g.trace.risk),
                )
            })
            .collect();
        v.push((id.clone(), rows));
    }
    v
}

/// One vehicle's CSV.
pub fn vehicle_csv(rows: &[Row]) -> String {
    let mut s = String::from("t,x,y,heading_rad,speed_mps,engaged,speed_cmd_mps,risk\n");
    s.reserve(rows.len() * 100);
    let mut buf = ryu::Buffer::new();
    for &(t, x, y, h, v, e, cmd, r) in rows {
        for f in [t, x, y, h, v] {
            s.push_str(buf.format(f));
            s.push(',');
        }
        s.push(if e { '1' } else { '0' });
        for f in [cmd, r] {
            s.push(',');
            s.push_str(buf.format(f));
        }
        s.push('\n');
    }
    s
}

/// Every pair's centre distance over time: (name "a - b", (t, distance) points), from the
/// vehicles' rows (same steps for all).
pub fn pair_distances(vehicles: &[(String, Vec<Row>)]) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut out = Vec::new();
    for (i, (a, ra)) in vehicles.iter().enumerate() {
        for (b, rb) in &vehicles[i + 1..] {
            let pts = ra
                .iter()
                .zip(rb)
                .map(|(p, q)| (p.0, (p.1 - q.1).hypot(p.2 - q.2)))
                .collect();
            out.push((format!("{a} - {b}"), pts));
        }
    }
    out
}

/// Write the CSVs and (unless `plots` is false) the plots of a fleet run into `dir`; the
/// files written.
pub fn write_fleet_files(
    dir: &Path,
    sc: &FleetScenario,
    out: &FleetOutput,
    plots: bool,
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let vehicles = vehicle_rows(sc, out);
    let mut written = Vec::new();
    for (name, rows) in &vehicles {
        let p = dir.join(format!("{}-{name}.csv", sc.name));
        std::fs::write(&p, vehicle_csv(rows)).map_err(|e| format!("{}: {e}", p.display()))?;
        written.push(p);
    }
    let pairs = pair_distances(&vehicles);
    let mut text = String::from("t");
    for (n, _) in &pairs {
        text.push(',');
        text.push_str(&n.replace(" - ", "-"));
    }
    text.push('\n');
    let steps = pairs.first().map_or(0, |(_, p)| p.len());
    let mut buf = ryu::Buffer::new();
    for k in 0..steps {
        text.push_str(buf.format(pairs[0].1[k].0));
        for (_, p) in &pairs {
            text.push(',');
            text.push_str(buf.format(p.get(k).map_or(f64::NAN, |x| x.1)));
        }
        text.push('\n');
    }
    let p = dir.join(format!("{}-pairs.csv", sc.name));
    std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    written.push(p);
    if plots {
        let traj: Vec<(String, Vec<(f64, f64)>)> = vehicles
            .iter()
            .map(|(n, r)| (n.clone(), r.iter().map(|x| (x.1, x.2)).collect()))
            .collect();
        let files = fleet_plots(dir, &sc.name, &traj, &pairs, sc.contact_m)
            .map_err(|e: PlotError| e.to_string())?;
        written.extend(files);
    }
    Ok(written)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn pairs_are_every_two_vehicles_and_their_distance() {
        let row = |t: f64, x: f64, y: f64| (t, x, y, 0.0, 1.0, true, 1.0, 0.0);
        let v = vec![
            (
                "master".to_owned(),
                vec![row(0.0, 0.0, 0.0), row(1.0, 0.0, 1.0)],
            ),
            (
                "s1".to_owned(),
                vec![row(0.0, 3.0, 4.0), row(1.0, 3.0, 5.0)],
            ),
            (
                "s2".to_owned(),
                vec![row(0.0, 0.0, -2.0), row(1.0, 0.0, -2.0)],
            ),
        ];
        let p = pair_distances(&v);
        let names: Vec<&str> = p.iter().map(|x| x.0.as_str()).collect();
        assert_eq!(names, ["master - s1", "master - s2", "s1 - s2"]);
        assert_eq!(p[0].1, vec![(0.0, 5.0), (1.0, 5.0)]);
        assert_eq!(p[1].1, vec![(0.0, 2.0), (1.0, 3.0)]);
        let csv = vehicle_csv(&v[1].1);
        assert_eq!(csv.lines().count(), 3);
        assert_eq!(csv.lines().nth(1).unwrap(), "0.0,3.0,4.0,0.0,1.0,1,1.0,0.0");
    }
}
