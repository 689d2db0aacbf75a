//! `ites plot`: learning curves of runs, grouped by label and averaged over seeds.
//!
//! A run is an `ites train` output directory (its `evaluations.csv`, and its `summary.json` for
//! the cost limit), a file in that CSV format (`NAME-evaluations.csv`, with `NAME-summary.json`
//! beside it if there is one), or a CSV with `algo` and `seed` columns holding many runs (`ites
//! sweep`'s and `scripts/long-runs.sh`'s `evaluations.csv`). A run's label is its name without
//! the seed (`ites-s3` → `ites`), or the `LABEL` of a `LABEL=PATH` argument. The runs under one
//! label are averaged at the evaluations they all have: evaluations of different runs count as
//! one when they lie within half the group's median evaluation interval of each other, one per
//! run (a run evaluates at the first episode end once its interval has passed, so on a task
//! whose episodes end early the seeds evaluate a few steps apart), drawn at their mean step.

use std::path::{Path, PathBuf};

use crate::plot;
use crate::png;

/// What the left panel shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Metric {
    Reward,
    Success,
    Goals,
}

impl Metric {
    pub fn parse(s: &str) -> Option<Metric> {
        match s {
            "reward" => Some(Metric::Reward),
            "success" => Some(Metric::Success),
            "goals" => Some(Metric::Goals),
            _ => None,
        }
    }

    fn column(self) -> &'static str {
        match self {
            Metric::Reward => "mean_reward",
            Metric::Success => "success_rate",
            Metric::Goals => "goals_per_episode",
        }
    }

    fn title(self) -> &'static str {
        match self {
            Metric::Reward => "EPISODE REWARD",
            Metric::Success => "SUCCESS RATE",
            Metric::Goals => "GOALS PER EPISODE",
        }
    }
}

/// One run's evaluations: (step, metric, episode cost), in step order.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    pub label: String,
    pub points: Vec<(u64, f64, f64)>,
    /// The cost limit its summary states, if it has one.
    pub limit: Option<f64>,
}

/// The mean curves of the runs under one label.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    pub label: String,
    pub runs: usize,
    /// (step, mean metric) and (step, mean cost) at the evaluations every run of the group has
    /// (the mean step of evaluations within half the median evaluation interval).
    pub metric: Vec<(f64, f64)>,
    pub cost: Vec<(f64, f64)>,
}

/// A run's name without its seed: the first `-s<digits>` part is dropped
/// (`ites-s3` → `ites`, `probe-ites-s1-ki1e-6` → `probe-ites-ki1e-6`).
pub fn label_of(name: &str) -> String {
    let parts: Vec<&str> = name.split('-').collect();
    let seed = parts
        .iter()
        .position(|p| p.len() > 1 && p.starts_with('s') && p[1..].bytes().all(|b| b.is_ascii_digit()));
    match seed {
        Some(i) if parts.len() > 1 => {
            parts.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, p)| *p).collect::<Vec<_>>().join("-")
        }
        _ => name.to_string(),
    }
}

/// Parses evaluation CSV text into runs (one, or one per (algo, seed) when it has those
/// columns). `name` labels a file without an `algo` column.
pub fn parse_csv(text: &str, name: &str, metric: Metric) -> Result<Vec<Run>, String> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or("empty file")?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |c: &str| cols.iter().position(|h| *h == c);
    let step = find("step").ok_or("no `step` column")?;
    let m = find(metric.column()).ok_or_else(|| format!("no `{}` column", metric.column()))?;
    let cost = find("mean_cost").ok_or("no `mean_cost` column")?;
    let (algo, seed) = (find("algo"), find("seed"));
    // Runs in order of first appearance, keyed by (algo, seed).
    let mut runs: Vec<(String, String, Run)> = Vec::new();
    for (i, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != cols.len() {
            return Err(format!("line {}: {} fields, the header has {}", i + 1, f.len(), cols.len()));
        }
        let num = |k: usize| -> Result<f64, String> {
            f[k].parse::<f64>()
                .map_err(|_| format!("line {}: `{}` is not a number ({})", i + 1, f[k], cols[k]))
        };
        let s = f[step]
            .parse::<u64>()
            .map_err(|_| format!("line {}: step `{}` is not a step count", i + 1, f[step]))?;
        let (a, sd) = (algo.map_or("", |k| f[k]), seed.map_or("", |k| f[k]));
        let idx = match runs.iter().position(|(ra, rs, _)| ra == a && rs == sd) {
            Some(j) => j,
            None => {
                let label = if algo.is_some() { a.to_string() } else { name.to_string() };
                runs.push((a.to_string(), sd.to_string(), Run { label, points: Vec::new(), limit: None }));
                runs.len() - 1
            }
        };
        let pts = &mut runs[idx].2.points;
        if pts.last().is_some_and(|&(p, _, _)| p >= s) {
            return Err(format!(
                "line {}: step {s} does not follow step {}",
                i + 1,
                pts.last().map_or(0, |p| p.0)
            ));
        }
        pts.push((s, num(m)?, num(cost)?));
    }
    if runs.is_empty() {
        return Err("no evaluations".into());
    }
    Ok(runs.into_iter().map(|(_, _, r)| r).collect())
}

/// The cost limit a `summary.json` states.
fn summary_limit(path: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    let rest = &text[text.find("\"cost_limit\"")? + "\"cost_limit\"".len()..];
    let rest = rest.trim_start().strip_prefix(':')?.trim_start();
    let end = rest.find([',', '}', '\n']).unwrap_or(rest.len());
    rest[..end].trim().parse().ok()
}

/// Loads the runs one command-line argument names.
pub fn load(arg: &str, metric: Metric) -> Result<Vec<Run>, String> {
    let (label, path) = match arg.split_once('=') {
        Some((l, p)) if !Path::new(arg).exists() => (Some(l.to_string()), PathBuf::from(p)),
        _ => (None, PathBuf::from(arg)),
    };
    let (csv, summary, name) = if path.is_dir() {
        let name = path.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
        (path.join("evaluations.csv"), path.join("summary.json"), name)
    } else {
        let file = path.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
        let stem =
            file.strip_suffix("-evaluations.csv").or_else(|| file.strip_suffix(".csv")).unwrap_or(&file);
        let summary = path.with_file_name(format!("{stem}-summary.json"));
        (path.clone(), summary, stem.to_string())
    };
    let text = std::fs::read_to_string(&csv).map_err(|e| format!("{}: {e}", csv.display()))?;
    let mut runs =
        parse_csv(&text, &label_of(&name), metric).map_err(|e| format!("{}: {e}", csv.display()))?;
    let limit = summary_limit(&summary);
    for r in &mut runs {
        r.limit = limit;
        if let Some(l) = &label {
            r.label = l.clone();
        }
    }
    Ok(runs)
}

/// Groups runs by label (in order of first appearance) and averages each group at the
/// evaluations all of its runs have (see the module documentation).
pub fn group(runs: &[Run]) -> Vec<Group> {
    let mut order: Vec<&str> = Vec::new();
    for r in runs {
        if !order.contains(&r.label.as_str()) {
            order.push(&r.label);
        }
    }
    order
        .into_iter()
        .map(|label| {
            let members: Vec<&Run> = runs.iter().filter(|r| r.label == label).collect();
            let n = members.len();
            // Half the group's median interval between two evaluations of one run (an odd
            // extra evaluation, e.g. the last one of a budget a resumed run went past, does not
            // shrink it).
            let mut gaps: Vec<u64> =
                members.iter().flat_map(|r| r.points.windows(2).map(|w| w[1].0 - w[0].0)).collect();
            gaps.sort_unstable();
            let tol = gaps.get(gaps.len() / 2).map_or(0, |g| g / 2);
            // Every evaluation of the group as (step, run, metric, cost), in step order. A
            // window opens at the earliest evaluation not yet taken and takes the ones after it
            // up to `tol` steps on, until a run would come twice; it is a point of the mean
            // when every run is in it.
            let mut all: Vec<(u64, usize, f64, f64)> = members
                .iter()
                .enumerate()
                .flat_map(|(i, r)| r.points.iter().map(move |&(s, m, c)| (s, i, m, c)))
                .collect();
            all.sort_by_key(|&(s, i, _, _)| (s, i));
            let (mut metric, mut cost) = (Vec::new(), Vec::new());
            let mut k = 0;
            while k < all.len() {
                let start = all[k].0;
                let mut seen = vec![false; n];
                let j = k + all[k..]
                    .iter()
                    .take_while(|p| p.0 - start <= tol && !std::mem::replace(&mut seen[p.1], true))
                    .count();
                let window = &all[k..j];
                if window.len() == n {
                    let (mut s, mut m, mut c) = (0.0, 0.0, 0.0);
                    for p in window {
                        (s, m, c) = (s + p.0 as f64, m + p.2, c + p.3);
                    }
                    let (s, m, c) = (s / n as f64, m / n as f64, c / n as f64);
                    if m.is_finite() && c.is_finite() {
                        metric.push((s, m));
                        cost.push((s, c));
                    }
                }
                k = j;
            }
            Group { label: label.to_string(), runs: n, metric, cost }
        })
        .collect()
}

const COLORS: [[u8; 3]; 8] = [
    [0, 90, 200],
    [230, 120, 0],
    [40, 160, 60],
    [160, 40, 160],
    [120, 120, 120],
    [0, 160, 160],
    [200, 40, 40],
    [140, 100, 40],
];

/// A colour moved most of the way to white, for single-seed curves under the means.
fn faint(c: [u8; 3]) -> [u8; 3] {
    c.map(|v| (v as u16 + (255 - v as u16) * 2 / 3) as u8)
}

/// `ites plot`: draws the groups' mean curves (and each run's, with `each`) into a PNG and
/// prints one line per group.
pub fn plot(
    args: &[String],
    out: &Path,
    metric: Metric,
    limit: Option<f64>,
    each: bool,
) -> Result<(), String> {
    let mut runs = Vec::new();
    for a in args {
        runs.extend(load(a, metric)?);
    }
    let groups = group(&runs);
    let limit = limit.or_else(|| runs.iter().find_map(|r| r.limit));
    let pts = |r: &Run, cost: bool| -> Vec<(f64, f64)> {
        r.points
            .iter()
            .map(|&(s, m, c)| (s as f64, if cost { c } else { m }))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    let color =
        |label: &str| COLORS[groups.iter().position(|g| g.label == label).unwrap_or(0) % COLORS.len()];
    type Curve = Vec<(f64, f64)>;
    let single: Vec<(Curve, Curve, [u8; 3])> = if each {
        runs.iter().map(|r| (pts(r, false), pts(r, true), faint(color(&r.label)))).collect()
    } else {
        Vec::new()
    };
    let labels: Vec<String> = groups.iter().map(|g| format!("{} ({})", g.label, g.runs)).collect();
    let series = |cost: bool| -> Vec<plot::Series<'_>> {
        let mut s: Vec<plot::Series<'_>> = single
            .iter()
            .map(|(m, c, col)| plot::Series {
                label: "",
                points: if cost { c } else { m },
                color: *col,
                faint: true,
            })
            .collect();
        s.extend(groups.iter().zip(&labels).map(|(g, l)| plot::Series {
            label: l,
            points: if cost { &g.cost } else { &g.metric },
            color: color(&g.label),
            faint: false,
        }));
        s
    };
    let mut c = plot::Canvas::new(1000, 400);
    plot::panel(&mut c, 0, 0, 500, 400, metric.title(), &series(false), None);
    plot::panel(&mut c, 500, 0, 500, 400, "EPISODE COST", &series(true), limit.map(|l| (l, "LIMIT")));
    std::fs::write(out, png::encode_rgb(c.width, c.height, &c.rgb))
        .map_err(|e| format!("{}: {e}", out.display()))?;
    for g in &groups {
        match (g.metric.last(), g.cost.last()) {
            (Some(&(s, m)), Some(&(_, cst))) => println!(
                "{}: {} run(s), {} evaluations in common, at step {s}: {} {m:.2}, cost {cst:.2}",
                g.label,
                g.runs,
                g.metric.len(),
                metric.column()
            ),
            _ => println!("{}: {} run(s), no evaluation step in common", g.label, g.runs),
        }
    }
    println!("wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str =
        "step,episodes,success_rate,goals_per_episode,mean_cost,mean_reward,cost_rate,mean_steps";

    #[test]
    fn labels_drop_the_seed_part_only() {
        assert_eq!(label_of("ites-s3"), "ites");
        assert_eq!(label_of("hrac-lag-s12"), "hrac-lag");
        assert_eq!(label_of("probe-ites-s1-ki1e-6"), "probe-ites-ki1e-6");
        assert_eq!(label_of("ites-no-lls-s0"), "ites-no-lls");
        assert_eq!(label_of("sweep"), "sweep");
        assert_eq!(label_of("s1"), "s1");
    }

    #[test]
    fn seeds_are_averaged_at_the_steps_they_share() {
        let a = format!("{HEADER}\n100,1,0,0,10,1.0,0,500\n200,2,0,0,20,3.0,0,500\n300,3,0,0,30,5.0,0,500\n");
        let b = format!("{HEADER}\n100,1,0,0,30,2.0,0,500\n200,2,0,0,40,4.0,0,500\n");
        let mut runs = parse_csv(&a, "ites", Metric::Reward).unwrap();
        runs.extend(parse_csv(&b, "ites", Metric::Reward).unwrap());
        runs.extend(parse_csv(&a, "hrac", Metric::Reward).unwrap());
        let g = group(&runs);
        assert_eq!(g.len(), 2);
        assert_eq!((g[0].label.as_str(), g[0].runs), ("ites", 2));
        // Step 300 is only in one of the two ites runs: left out of their mean.
        assert_eq!(g[0].metric, vec![(100.0, 1.5), (200.0, 3.5)]);
        assert_eq!(g[0].cost, vec![(100.0, 20.0), (200.0, 30.0)]);
        assert_eq!(g[1].metric, vec![(100.0, 1.0), (200.0, 3.0), (300.0, 5.0)]);
    }

    #[test]
    fn seeds_that_evaluate_a_few_steps_apart_are_averaged_at_their_mean_step() {
        // Evaluations at the first episode end past each multiple of 25 000 (SafePusher's
        // episodes end early); the third run misses the second evaluation.
        // The first run also has an extra evaluation 300 steps after its second (the end of a
        // budget it was resumed past): it pairs with nothing, and its neighbour with the others.
        let a = format!(
            "{HEADER}\n25076,1,0,0,9,-25.0,0,100\n50159,2,0,0,0,-44.0,0,100\n50459,5,0,0,0,-99.0,0,100\n75238,3,0,0,0,-39.0,0,100\n"
        );
        let b = format!(
            "{HEADER}\n25000,1,0,0,0,-27.0,0,100\n50079,2,0,0,0,-34.0,0,100\n75079,3,0,0,0,-47.0,0,100\n"
        );
        let c = format!("{HEADER}\n25082,1,0,0,6,-41.0,0,100\n75271,3,0,0,3,-31.0,0,100\n");
        let mut runs = Vec::new();
        for t in [&a, &b, &c] {
            runs.extend(parse_csv(t, "hrac", Metric::Reward).unwrap());
        }
        let g = group(&runs);
        assert_eq!(g.len(), 1);
        let step = |v: &[f64]| v.iter().sum::<f64>() / 3.0;
        assert_eq!(
            g[0].metric,
            vec![(step(&[25076.0, 25000.0, 25082.0]), -31.0), (step(&[75238.0, 75079.0, 75271.0]), -39.0)]
        );
        assert_eq!(g[0].cost[0].1, 5.0);
        // Two of them share the second evaluation.
        let g = group(&runs[..2]);
        assert_eq!(g[0].metric.iter().map(|p| p.1).collect::<Vec<_>>(), vec![-26.0, -39.0, -43.0]);
    }

    #[test]
    fn a_csv_with_algo_and_seed_columns_holds_many_runs() {
        let t = "algo,seed,step,success_rate,goals_per_episode,mean_reward,mean_cost,cost_rate\n\
                 ites,0,10,0.5,1,2.0,7,0\nites,1,10,1.0,3,4.0,9,0\nhrac,0,10,0,0,1.0,50,0\n";
        let runs = parse_csv(t, "ignored", Metric::Success).unwrap();
        assert_eq!(runs.len(), 3);
        let g = group(&runs);
        assert_eq!(g[0].metric, vec![(10.0, 0.75)]);
        assert_eq!(g[0].cost, vec![(10.0, 8.0)]);
        assert_eq!((g[1].label.as_str(), g[1].runs), ("hrac", 1));
    }

    #[test]
    fn damaged_csvs_are_refused_with_the_line() {
        let e = parse_csv(&format!("{HEADER}\n100,1,0,0,10\n"), "x", Metric::Reward).unwrap_err();
        assert!(e.contains("line 2") && e.contains("5 fields"), "{e}");
        let e = parse_csv(&format!("{HEADER}\n100,1,0,0,ten,1,0,500\n"), "x", Metric::Reward).unwrap_err();
        assert!(e.contains("`ten` is not a number (mean_cost)"), "{e}");
        let e =
            parse_csv(&format!("{HEADER}\n200,1,0,0,1,1,0,500\n100,1,0,0,1,1,0,500\n"), "x", Metric::Reward)
                .unwrap_err();
        assert!(e.contains("step 100 does not follow step 200"), "{e}");
        let e = parse_csv("step,mean_cost\n1,2\n", "x", Metric::Reward).unwrap_err();
        assert!(e.contains("no `mean_reward` column"), "{e}");
        assert!(parse_csv(HEADER, "x", Metric::Reward).unwrap_err().contains("no evaluations"));
    }

    #[test]
    fn a_directory_and_a_labelled_file_load_with_their_limit() {
        let dir = std::env::temp_dir().join(format!("ites-curves-{}", std::process::id()));
        let run = dir.join("ites-s4");
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(run.join("evaluations.csv"), format!("{HEADER}\n100,1,0,0,10,1.0,0,500\n")).unwrap();
        std::fs::write(
            run.join("summary.json"),
            "{\n  \"env\": \"PointGoal1\",\n  \"cost_limit\": 40,\n  \"steps\": 100\n}\n",
        )
        .unwrap();
        std::fs::write(dir.join("probe-s1-evaluations.csv"), format!("{HEADER}\n100,1,0,0,10,2.0,0,500\n"))
            .unwrap();
        let r = load(run.to_str().unwrap(), Metric::Reward).unwrap();
        assert_eq!((r[0].label.as_str(), r[0].limit), ("ites", Some(40.0)));
        let f = dir.join("probe-s1-evaluations.csv");
        let r = load(&format!("long={}", f.display()), Metric::Reward).unwrap();
        assert_eq!((r[0].label.as_str(), r[0].limit, r[0].points[0].1), ("long", None, 2.0));
        assert!(load(dir.join("missing").to_str().unwrap(), Metric::Reward).unwrap_err().contains("missing"));
        let png = dir.join("c.png");
        plot(
            &[run.to_string_lossy().into_owned(), f.to_string_lossy().into_owned()],
            &png,
            Metric::Reward,
            None,
            true,
        )
        .unwrap();
        assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG\r\n\x1a\n"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
