//! Every file of the reference outputs: v2 with the human filter on and off, EC from the embedded previous
//! frame, v1, and the scorer internals. Discrete values exactly, continuous ones within 1e-6 (README §4).

mod common;
use common::*;
use drivestack_pdm::comfort::COMFORT_CHECKS;
use drivestack_pdm::metrics::ProposalEval;
use drivestack_pdm::{MetricCache, PreparedCache, V2Options, V2SubScores, Version};
use serde_json::Value;
use std::collections::BTreeSet;

struct Check {
    name: String,
    errors: Vec<String>,
}

impl Check {
    fn exact(&mut self, what: &str, got: f64, want: &Value) {
        match want.as_f64() {
            Some(w) if w == got => {}
            _ => self.errors.push(format!("{}: {what}: got {got}, want {want}", self.name)),
        }
    }
    fn close(&mut self, what: &str, got: f64, want: &Value) {
        match want.as_f64() {
            Some(w) if (w - got).abs() <= 1e-6 => {}
            _ => self.errors.push(format!("{}: {what}: got {got}, want {want}", self.name)),
        }
    }
    fn opt_exact(&mut self, what: &str, got: Option<f64>, want: &Value) {
        match (got, want.is_null()) {
            (None, true) => {}
            (Some(g), false) => self.exact(what, g, want),
            _ => self.errors.push(format!("{}: {what}: got {got:?}, want {want}", self.name)),
        }
    }
    fn step(&mut self, what: &str, got: Option<usize>, want: &Value) {
        let w = want.as_u64().map(|v| v as usize);
        if got != w {
            self.errors.push(format!("{}: {what}: got {got:?}, want {want}", self.name));
        }
    }
    fn v2_scores(&mut self, what: &str, s: &V2SubScores, want: &Value) {
        for (k, v) in s.named() {
            if k == "EP" {
                self.close(&format!("{what}.{k}"), v, &want[k]);
            } else {
                self.exact(&format!("{what}.{k}"), v, &want[k]);
            }
        }
    }
    fn eval_internals(&mut self, what: &str, e: &ProposalEval, areas: &Value, centers: &Value) {
        let got: Vec<[u64; 3]> =
            e.ego_areas.iter().map(|a| [a.multiple_lanes as u64, a.non_drivable as u64, a.oncoming as u64]).collect();
        let want: Vec<[u64; 3]> = areas
            .as_array()
            .expect("areas")
            .iter()
            .map(|r| {
                let r = r.as_array().expect("row");
                [r[0].as_u64().unwrap_or(9), r[1].as_u64().unwrap_or(9), r[2].as_u64().unwrap_or(9)]
            })
            .collect();
        if got != want {
            let first = (0..41).find(|&t| got.get(t) != want.get(t));
            self.errors.push(format!("{}: {what} ego_areas differ first at step {first:?}", self.name));
        }
        for (t, c) in centers.as_array().expect("centers").iter().enumerate() {
            let (x, y) = (c[0].as_f64().unwrap_or(f64::NAN), c[1].as_f64().unwrap_or(f64::NAN));
            if (e.centers[t].x - x).abs() > 1e-6 || (e.centers[t].y - y).abs() > 1e-6 {
                self.errors.push(format!("{}: {what} ego_center[{t}] differs", self.name));
                break;
            }
        }
    }
    fn checks(&mut self, what: &str, got: Option<&[bool; 6]>, want: &Value) {
        match (got, want.is_null()) {
            (None, true) => {}
            (Some(g), false) => {
                for (i, k) in COMFORT_CHECKS.iter().enumerate() {
                    if want[*k].as_bool() != Some(g[i]) {
                        self.errors.push(format!("{}: {what}.{k}: got {}, want {}", self.name, g[i], want[*k]));
                    }
                }
            }
            _ => self.errors.push(format!("{}: {what}: got {got:?}, want {want}", self.name)),
        }
    }
}

fn contacts(p: &PreparedCache, e: &ProposalEval) -> BTreeSet<(u64, String)> {
    e.contacts.iter().map(|&(t, k)| (t as u64, p.track_token(Version::V2, k).unwrap_or("?").to_string())).collect()
}

fn want_contacts(v: &Value) -> BTreeSet<(u64, String)> {
    v.as_array()
        .expect("contacts")
        .iter()
        .map(|c| (c[0].as_u64().unwrap_or(u64::MAX), c[1].as_str().unwrap_or("").to_string()))
        .collect()
}

#[test]
fn every_expected_file_is_reproduced() {
    let mut all = Vec::new();
    for name in scenario_names() {
        let cache = MetricCache::read(scenario_path(&name)).expect("scenario parses");
        let exp = expected(&name);
        let mut c = Check { name: name.clone(), errors: Vec::new() };
        let p = PreparedCache::new(&cache).expect("prepares");
        let on = p.score_v2(&cache.trajectory, V2Options { human_filter: true }).expect("scores");
        let off = p.score_v2(&cache.trajectory, V2Options { human_filter: false }).expect("scores");
        let v2 = &exp["v2"];
        for (label, r) in [("human_filter_on", &on), ("human_filter_off", &off)] {
            let w = &v2[label];
            c.v2_scores(label, &r.scores, w);
            c.opt_exact(&format!("{label}.EC"), r.ec, &w["EC"]);
            c.exact(
                &format!("{label}.multiplicative_metrics_prod"),
                r.multiplicative,
                &w["multiplicative_metrics_prod"],
            );
            c.close(&format!("{label}.EPDMS"), r.epdms, &w["EPDMS"]);
            c.close(&format!("{label}.EPDMS_no_ec"), r.epdms_no_ec, &w["EPDMS_no_ec"]);
            c.close(&format!("{label}.pdm_score_column"), r.pdm_score_column, &w["pdm_score_column"]);
        }
        c.opt_exact("EC", on.ec, &v2["EC"]);
        match (&on.ec_rms, v2["EC_rms"].is_null()) {
            (None, true) => {}
            (Some(r), false) => {
                let w = &v2["EC_rms"];
                c.close("EC_rms.acceleration", r.acceleration, &w["acceleration"]);
                c.close("EC_rms.jerk", r.jerk, &w["jerk"]);
                c.close("EC_rms.yaw_rate", r.yaw_rate, &w["yaw_rate"]);
                c.close("EC_rms.yaw_accel", r.yaw_accel, &w["yaw_accel"]);
            }
            (got, _) => c.errors.push(format!("{name}: EC_rms: got {got:?}, want {}", v2["EC_rms"])),
        }
        let changed: BTreeSet<&str> = on.human_filter_changed.iter().copied().collect();
        let want_changed: BTreeSet<&str> =
            v2["human_filter_changed"].as_array().expect("list").iter().filter_map(|v| v.as_str()).collect();
        if changed != want_changed {
            c.errors.push(format!("{name}: human_filter_changed {changed:?} vs {want_changed:?}"));
        }
        match (p.human_scores(), v2["human_scores"].is_null()) {
            (None, true) => {}
            (Some(h), false) => c.v2_scores("human_scores", h, &v2["human_scores"]),
            (h, _) => c.errors.push(format!("{name}: human_scores presence {:?}", h.is_some())),
        }
        c.v2_scores("model_raw_scores", &off.raw, &v2["model_raw_scores"]);
        c.v2_scores("pdm_reference_scores", &p.pdm_scores_v2(&off.eval), &v2["pdm_reference_scores"]);
        let pdm = p.pdm_eval_v2();
        c.close("progress_raw[0]", pdm.progress_raw, &v2["progress_raw"][0]);
        c.close("progress_raw[1]", off.eval.progress_raw, &v2["progress_raw"][1]);
        c.step("at_fault_collision_step[0]", pdm.at_fault_collision_step, &v2["at_fault_collision_step"][0]);
        c.step("at_fault_collision_step[1]", off.eval.at_fault_collision_step, &v2["at_fault_collision_step"][1]);
        c.step("ttc_violation_step[0]", pdm.ttc_violation_step, &v2["ttc_violation_step"][0]);
        c.step("ttc_violation_step[1]", off.eval.ttc_violation_step, &v2["ttc_violation_step"][1]);
        c.eval_internals("model", &off.eval, &v2["ego_areas"]["model"], &v2["ego_center"]["model"]);
        c.eval_internals("pdm_reference", pdm, &v2["ego_areas"]["pdm_reference"], &v2["ego_center"]["pdm_reference"]);
        if contacts(&p, &off.eval) != want_contacts(&v2["model_contacts"]) {
            c.errors.push(format!("{name}: model_contacts differ"));
        }
        if contacts(&p, pdm) != want_contacts(&v2["pdm_reference_contacts"]) {
            c.errors.push(format!("{name}: pdm_reference_contacts differ"));
        }
        let dropped: Vec<&str> = p.dropped_initial_overlap_tracks().iter().map(String::as_str).collect();
        let want_dropped: Vec<&str> =
            v2["dropped_initial_overlap_tracks"].as_array().expect("list").iter().filter_map(|v| v.as_str()).collect();
        if dropped != want_dropped {
            c.errors.push(format!("{name}: dropped tracks {dropped:?} vs {want_dropped:?}"));
        }
        c.checks("comfort_checks_41", Some(&off.eval.comfort_checks_41), &v2["comfort_checks_41"]);
        c.checks("comfort_checks_history", off.eval.comfort_checks_history.as_ref(), &v2["comfort_checks_history"]);

        // v1.
        let v1 = &exp["v1"];
        let r1 = p.score_v1(&cache.trajectory).expect("v1 scores");
        for (k, v) in [("NC", r1.nc), ("DAC", r1.dac), ("TTC", r1.ttc), ("C", r1.c), ("DDC", r1.ddc)] {
            c.exact(&format!("v1.{k}"), v, &v1[k]);
        }
        c.close("v1.EP", r1.ep, &v1["EP"]);
        c.close("v1.PDMS", r1.pdms, &v1["PDMS"]);
        let pdm1 = p.pdm_eval_v1().expect("v1 horizon");
        c.close("v1.progress_raw[0]", pdm1.progress_raw, &v1["progress_raw"][0]);
        c.close("v1.progress_raw[1]", r1.eval.progress_raw, &v1["progress_raw"][1]);
        c.step("v1.at_fault_collision_step[0]", pdm1.at_fault_collision_step, &v1["at_fault_collision_step"][0]);
        c.step("v1.at_fault_collision_step[1]", r1.eval.at_fault_collision_step, &v1["at_fault_collision_step"][1]);
        c.step("v1.ttc_violation_step[0]", pdm1.ttc_violation_step, &v1["ttc_violation_step"][0]);
        c.step("v1.ttc_violation_step[1]", r1.eval.ttc_violation_step, &v1["ttc_violation_step"][1]);
        c.checks("v1.comfort_checks_41", Some(&r1.eval.comfort_checks_41), &v1["comfort_checks_41"]);
        let pr = &v1["pdm_reference_scores"];
        c.exact("v1.pdm.NC", pdm1.nc, &pr["NC"]);
        c.exact("v1.pdm.DAC", pdm1.dac, &pr["DAC"]);
        c.exact("v1.pdm.TTC", pdm1.ttc, &pr["TTC"]);
        c.exact("v1.pdm.C", pdm1.comfort, &pr["C"]);
        c.exact("v1.pdm.DDC", pdm1.ddc, &pr["DDC"]);
        c.close("v1.pdm.EP", p.pdm_ep_v1(&r1.eval).unwrap_or(f64::NAN), &pr["EP"]);

        eprintln!("{name}: {} mismatches", c.errors.len());
        all.extend(c.errors);
    }
    assert!(all.is_empty(), "{} mismatches:\n{}", all.len(), all.join("\n"));
}
