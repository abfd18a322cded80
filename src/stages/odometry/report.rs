//! `report.json`, `report.md` and the terminal summary: per route the seed study's table
//! (method, mean relative error ± std) with a per-class breakdown, then per drive details.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{json, Value};
use ugv_algo::traj::metrics::{PairRule, Stats};

use super::config::OdometryConfig;
use super::drive::{cell, method_json, DriveResult, SCHEMA};

/// Route → method → all its pair errors, in first-seen order.
type RouteErrors = Vec<(String, Vec<(String, Vec<f64>)>)>;

fn by_route(results: &[DriveResult]) -> RouteErrors {
    let mut out: RouteErrors = Vec::new();
    for d in results {
        let idx = match out.iter().position(|(r, _)| *r == d.route) {
            Some(i) => i,
            None => {
                out.push((d.route.clone(), Vec::new()));
                out.len() - 1
            }
        };
        for m in &d.methods {
            let methods = &mut out[idx].1;
            let k = match methods.iter().position(|(n, _)| *n == m.method) {
                Some(k) => k,
                None => {
                    methods.push((m.method.clone(), Vec::new()));
                    methods.len() - 1
                }
            };
            let entry = &mut methods[k];
            for (_, e, _, _) in &m.series {
                entry.1.push(*e);
            }
        }
    }
    out
}

/// Per-class error lists need the class names; filled from each drive's classes.
fn route_classes(
    results: &[DriveResult],
    route: &str,
    method: &str,
    classes: &[String],
) -> BTreeMap<String, Vec<f64>> {
    let mut out: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for d in results.iter().filter(|d| d.route == route) {
        for m in d.methods.iter().filter(|m| m.method == method) {
            for (_, e, _, c) in &m.series {
                if let Some(c) = c {
                    out.entry(classes[*c].clone()).or_default().push(*e);
                }
            }
        }
    }
    out
}

/// The JSON summary.
pub fn summary(
    results: &[DriveResult],
    cfg: &OdometryConfig,
    rule: &PairRule,
    t_max_diff: f64,
    names: &super::drive::ReportNames,
    files: &[String],
) -> Value {
    let classes = &cfg.environment.classes;
    let routes: Vec<Value> = by_route(results)
        .into_iter()
        .map(|(route, methods)| {
            let ms: Vec<Value> = methods
                .iter()
                .map(|(name, errs)| {
                    let pc = route_classes(results, &route, name, classes);
                    json!({
                        "method": name,
                        "rpe_trans_m": Stats::of(errs),
                        "per_class": pc.iter().map(|(k, v)| (k.clone(), json!(Stats::of(v)))).collect::<serde_json::Map<_, _>>(),
                    })
                })
                .collect();
            json!({"route": route, "methods": ms})
        })
        .collect();
    let drives: Vec<Value> = results
        .iter()
        .map(|d| {
            json!({
                "name": d.name,
                "route": d.route,
                "duration_s": d.duration_s,
                "distance_m": d.distance_m,
                "class_seconds": d.class_seconds,
                "methods": d.methods.iter().map(method_json).collect::<Vec<_>>(),
                "autolabel_segments": d.autolabels.len(),
                "driving_quality": d.quality,
                "classifier": d.classifier,
            })
        })
        .collect();
    json!({
        "schema": SCHEMA,
        "tool": {"name": "ugvdata", "version": env!("CARGO_PKG_VERSION")},
        "pipeline": names.pipeline,
        "labels": names.labels,
        "predictions": names.predictions,
        "classifier": names.classifier,
        "metric": {
            "delta": rule.delta,
            "delta_unit": rule.unit.name(),
            "all_pairs": rule.all_pairs,
            "rel_tol": rule.rel_tol,
            "t_max_diff_s": t_max_diff,
            "association": cfg.association,
            "projection": "xy",
            "ape_alignment": "se3",
        },
        "sensors": cfg.sensors.iter().map(|s| json!({"name": s.name, "role": s.role, "fields": s.fields, "differential": s.differential, "gate": s.gate})).collect::<Vec<_>>(),
        "configurations": cfg.configurations,
        "routes": routes,
        "drives": drives,
        "files": files,
    })
}

/// `report.md`.
pub fn markdown(results: &[DriveResult], summary: &Value) -> String {
    let m = &summary["metric"];
    let mut s = String::from("# Odometry evaluation\n\n");
    s += &format!(
        "Relative displacement error (Burgard et al. 2009): pose pairs {} {} apart ({}), translation error of \
         (Q_i⁻¹Q_j)⁻¹(P_i⁻¹P_j) in metres, in the xy plane; association with ground truth by {} stamp within {} s. \
         APE after SE(3) Umeyama alignment. Written by ugvdata {}.\n\n",
        m["delta"],
        m["delta_unit"].as_str().unwrap_or(""),
        if m["all_pairs"].as_bool() == Some(true) { "all pairs" } else { "consecutive pairs" },
        m["association"].as_str().unwrap_or(""),
        m["t_max_diff_s"],
        summary["tool"]["version"].as_str().unwrap_or("")
    );
    if let Some(c) = summary["configurations"]
        .as_object()
        .filter(|c| !c.is_empty())
    {
        let names: Vec<&str> = summary["sensors"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|v| v["name"].as_str())
            .collect();
        s += &format!(
            "Sensor configurations λ = [{}]:\n\n| class | λ |\n| --- | --- |\n",
            names.join(", ")
        );
        for (k, v) in c {
            s += &format!("| {k} | {v} |\n");
        }
        s += "\n";
    }
    for r in summary["routes"].as_array().into_iter().flatten() {
        s += &format!("## Route `{}`\n\n", r["route"].as_str().unwrap_or(""));
        let mut classes: Vec<String> = Vec::new();
        for mm in r["methods"].as_array().into_iter().flatten() {
            for k in mm["per_class"]
                .as_object()
                .into_iter()
                .flatten()
                .map(|(k, _)| k.clone())
            {
                if !classes.contains(&k) {
                    classes.push(k);
                }
            }
        }
        s += "| method | mean relative error (m) ± std | RMSE | median | max | pairs |";
        for c in &classes {
            s += &format!(" {c} |");
        }
        s += "\n| --- | ---: | ---: | ---: | ---: | ---: |";
        s += &" ---: |".repeat(classes.len());
        s += "\n";
        for mm in r["methods"].as_array().into_iter().flatten() {
            let st: Stats = stats_of(&mm["rpe_trans_m"]);
            s += &format!(
                "| {} | {} | {:.3} | {:.3} | {:.3} | {} |",
                mm["method"].as_str().unwrap_or(""),
                cell(&st),
                st.rmse,
                st.median,
                st.max,
                st.n
            );
            for c in &classes {
                let v = &mm["per_class"][c];
                s += &if v.is_null() {
                    " – |".to_string()
                } else {
                    format!(" {} |", cell(&stats_of(v)))
                };
            }
            s += "\n";
        }
        s += "\n";
    }
    for d in results {
        s += &format!("## Drive `{}` (route `{}`)\n\n", d.name, d.route);
        s += &format!("![relative error over time](plots/{}-rpe.svg)\n![trajectories from above](plots/{}-trajectories.svg)\n\n", d.name, d.name);
        s += "| method | matched | RPE trans mean ± std (m) | RPE rot mean ± std (deg) | APE rmse (m) |\n| --- | ---: | ---: | ---: | ---: |\n";
        for m in &d.methods {
            s += &format!(
                "| {} | {} | {} | {:.3} ± {:.3} | {:.3} |\n",
                m.method,
                m.matched,
                cell(&m.rpe.trans_m),
                m.rpe.rot_deg.mean,
                m.rpe.rot_deg.std,
                m.ape.trans_m.rmse
            );
        }
        if let Some(q) = &d.quality {
            s += "\nDriving quality (minimum wall distance per LiDAR scan; variance lower is steadier):\n\n| direction | scans | left mean (m) | left variance (m²) | right mean (m) | right variance (m²) |\n| --- | ---: | ---: | ---: | ---: | ---: |\n";
            for (k, v) in q {
                s += &format!(
                    "| {k} | {} | {:.3} | {:.5} | {:.3} | {:.5} |\n",
                    v.scans, v.left.mean_m, v.left.variance_m2, v.right.mean_m, v.right.variance_m2
                );
            }
        }
        if !d.class_seconds.is_empty() {
            s += "\nTime per class: ";
            s += &d
                .class_seconds
                .iter()
                .map(|(k, v)| format!("{k} {v:.1} s"))
                .collect::<Vec<_>>()
                .join(", ");
            s += "\n";
        }
        for m in d
            .methods
            .iter()
            .filter_map(|m| m.sensors.as_ref().map(|s| (m, s)))
        {
            s += &format!("\n`{}` updates: ", m.0.method);
            s +=
                &m.1.iter()
                    .map(|(k, c)| {
                        format!(
                            "{k} used {} / rejected {} / ignored {} / skipped {}",
                            c.used, c.rejected, c.ignored, c.skipped
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; ");
            s += "\n";
        }
        s += "\n";
    }
    s
}

fn stats_of(v: &Value) -> Stats {
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    Stats {
        rmse: f("rmse"),
        mean: f("mean"),
        median: f("median"),
        std: f("std"),
        min: f("min"),
        max: f("max"),
        n: v["n"].as_u64().unwrap_or(0) as usize,
    }
}

/// The terminal summary.
pub fn text(results: &[DriveResult], out: &Path) -> String {
    let mut s = format!("{}: {} drive(s)\n", out.display(), results.len());
    for d in results {
        s += &format!("  {} (route {}):\n", d.name, d.route);
        for m in &d.methods {
            s += &format!(
                "    {:<10} RPE {} m   APE rmse {:.3} m   ({} poses)\n",
                m.method,
                cell(&m.rpe.trans_m),
                m.ape.trans_m.rmse,
                m.matched
            );
        }
    }
    s
}
