//! The dashboard's HTML: a shell page (styles and a few lines of JS that fetch `live` every
//! [`REFRESH_MS`] and swap it in) and the live fragment, rendered on the server from a
//! [`View`]: status, charts, the actors table, versions and checkpoints, evaluations and the
//! picture of the latest evaluation episode. Nothing is loaded from outside the binary.

use super::svg::{Series, escape, line_chart};
use crate::serve::board::{Snapshot, windowed_rates};
use crate::serve::state::ActorRow;
use std::fmt::Write;

/// How often the page fetches the live fragment, milliseconds.
pub const REFRESH_MS: u64 = 5000;
/// Actors listed (the most recently heard from); the rest are counted.
pub const ACTORS_LISTED: usize = 200;

const STYLE: &str = "body{font:13px system-ui,sans-serif;margin:12px;color:#222;background:#fafafa}h1{font-size:18px;margin:0 0 8px}h2{font-size:14px;margin:14px 0 6px}\
.s{display:flex;flex-wrap:wrap;gap:6px}.s div{background:#fff;border:1px solid #ddd;border-radius:4px;padding:4px 8px}.s b{font-size:15px}\
.g{display:flex;flex-wrap:wrap;gap:6px}.chart{background:#fff;border:1px solid #ddd;border-radius:4px}.chart text{font-size:10px;fill:#555}.chart .t{font-size:11px;fill:#222;font-weight:600}\
.chart .y{text-anchor:end}.chart .e{text-anchor:end}.chart .m{text-anchor:middle}.chart .l{text-anchor:end;font-size:10px}.chart .a{stroke:#999;fill:none}.chart .n{fill:#999}\
table{border-collapse:collapse;background:#fff}td,th{border:1px solid #ddd;padding:2px 6px;text-align:right}th{background:#eee}td:first-child{text-align:left}\
.bad{color:#b00}.warn{color:#a60}#err{color:#b00}img{max-width:100%;border:1px solid #ddd}.cols{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}";

/// The shell page around the first fragment.
pub fn shell(name: &str, fragment: &str) -> String {
    format!(
        r#"<!doctype html><html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width"><title>mantm · {name}</title><style>{STYLE}</style></head><body><h1>mantm learner · {name} <span id="err"></span></h1><div id="live" data-refreshes="0">{fragment}</div><script>
const live=document.getElementById('live'),err=document.getElementById('err');let n=0;
async function refresh(){{try{{const r=await fetch('live',{{credentials:'same-origin',cache:'no-store'}});if(r.ok){{live.innerHTML=await r.text();live.dataset.refreshes=++n;err.textContent=''}}else err.textContent='refresh failed: HTTP '+r.status}}catch(e){{err.textContent='learner unreachable'}}setTimeout(refresh,{REFRESH_MS})}}
refresh();
</script></body></html>"#,
        name = escape(name)
    )
}

/// What one fragment shows.
pub struct View {
    /// The board's copy.
    pub board: Snapshot,
    /// Current policy version.
    pub version: u64,
    /// Learner incarnation (names versions across restarts).
    pub incarnation: u64,
    /// Kept checkpoint versions of this run.
    pub checkpoints: Vec<u64>,
    /// The actors table and the number of entries in all.
    pub actors: (Vec<ActorRow>, usize),
    /// Counters: accepted chunks, transitions, env steps, refused, duplicates, trained.
    pub counters: [u64; 6],
    /// Chunks in the queue.
    pub queue_depth: usize,
    /// Actors heard from in the last 30 s.
    pub connected: usize,
    /// Most versions a chunk's policy may lag.
    pub max_policy_lag: u64,
    /// The learner is stopping.
    pub stopping: bool,
}

fn stat(out: &mut String, label: &str, id: &str, value: impl std::fmt::Display) {
    let _ = write!(out, r#"<div>{label}<br><b id="{id}">{value}</b></div>"#);
}

fn age(secs: f64) -> String {
    if secs < 120.0 { format!("{secs:.0} s") } else if secs < 7200.0 { format!("{:.0} min", secs / 60.0) } else { format!("{:.1} h", secs / 3600.0) }
}

/// The live fragment.
pub fn fragment(v: &View) -> String {
    let mut out = String::with_capacity(48 * 1024);
    let [chunks, transitions, env_steps, refused, duplicates, trained] = v.counters;
    out.push_str(r#"<div class="s">"#);
    stat(&mut out, "policy version", "policy-version", v.version);
    stat(&mut out, "state", "state", if v.stopping { "stopping" } else { "training" });
    stat(&mut out, "uptime", "uptime", age(v.board.uptime_s));
    stat(&mut out, "connected actors", "connected", v.connected);
    stat(&mut out, "chunks accepted", "chunks", chunks);
    stat(&mut out, "transitions accepted / trained", "transitions", format!("{transitions} / {trained}"));
    stat(&mut out, "env steps", "env-steps", env_steps);
    stat(&mut out, "refused / duplicate", "refused", format!("{refused} / {duplicates}"));
    stat(&mut out, "queue depth", "queue", v.queue_depth);
    if let Some((_, rate)) = windowed_rates(&v.board.samples, |s| s.transitions_total).last() {
        stat(&mut out, "transitions/s (30 s)", "tps", format!("{rate:.0}"));
    }
    if let Some(s) = v.board.samples.last() {
        stat(&mut out, "RSS", "rss", format!("{:.0} MiB", s.rss_mib));
    }
    out.push_str("</div>");
    charts(&mut out, &v.board);
    out.push_str(r#"<div class="cols"><div>"#);
    actors_table(&mut out, v);
    out.push_str("</div><div>");
    versions_table(&mut out, v);
    evaluations_table(&mut out, &v.board);
    out.push_str("</div></div>");
    match &v.board.greedy {
        Some(g) if g.picture.is_some() => {
            let _ = write!(out, r#"<h2>latest evaluation episode (update {u})</h2><img id="episode" alt="evaluation episode of update {u}" src="episode.png?u={u}">"#, u = g.update);
        }
        _ => out.push_str("<h2>latest evaluation episode</h2><p>none yet: the first greedy evaluation draws one</p>"),
    }
    out
}

fn charts(out: &mut String, b: &Snapshot) {
    let by_update = |f: fn(&crate::runlog::Row) -> Option<f64>| b.rows.iter().filter_map(|r| Some((r.update as f64, f(r)?))).collect::<Vec<_>>();
    let by_time = |f: fn(&crate::serve::board::Sample) -> f64| b.samples.iter().map(|s| (s.t_s / 60.0, f(s))).collect::<Vec<_>>();
    let rate = |total| windowed_rates(&b.samples, total).into_iter().map(|(t, r)| (t / 60.0, r)).collect::<Vec<_>>();
    let one = |name, colour, points| vec![Series { name, colour, points }];
    out.push_str(r#"<h2>training</h2><div class="g">"#);
    let panels = [
        line_chart("reward per agent-episode", "update", &one("reward", "#c33", by_update(|r| Some(r.reward)))),
        line_chart("greedy evaluation Steps (N = 3)", "update", &one("Steps", "#36c", by_update(|r| r.eval_steps))),
        line_chart("Coverage", "update", &[
            Series { name: "greedy", colour: "#36c", points: by_update(|r| r.eval_coverage) },
            Series { name: "training", colour: "#999", points: by_update(|r| Some(r.train_coverage)) },
        ]),
        line_chart("actor (policy) loss", "update", &one("policy", "#a3a", by_update(|r| Some(r.policy_loss)))),
        line_chart("critic (value) loss", "update", &one("value", "#3a3", by_update(|r| Some(r.value_loss)))),
        line_chart("entropy", "update", &one("entropy", "#c80", by_update(|r| Some(r.entropy)))),
        line_chart("approx KL", "update", &one("KL", "#555", by_update(|r| Some(r.approx_kl)))),
    ];
    for p in panels {
        out.push_str(&p);
    }
    out.push_str(r#"</div><h2>service</h2><div class="g">"#);
    let panels = [
        line_chart("transitions/s accepted (30 s mean)", "minutes", &one("transitions/s", "#36c", rate(|s| s.transitions_total))),
        line_chart("env steps/s accepted (30 s mean)", "minutes", &one("env steps/s", "#3a3", rate(|s| s.env_steps_total))),
        line_chart("queue depth, chunks", "minutes", &one("queue", "#c80", by_time(|s| s.queue_depth))),
        line_chart("connected actors", "minutes", &one("actors", "#a3a", by_time(|s| s.connected_actors))),
        line_chart("learner RSS, MiB", "minutes", &one("RSS", "#c33", by_time(|s| s.rss_mib))),
    ];
    for p in panels {
        out.push_str(&p);
    }
    out.push_str("</div>");
}

fn actors_table(out: &mut String, v: &View) {
    let (rows, total) = &v.actors;
    let _ = write!(out, r#"<h2>actors ({total} known, {} connected)</h2><table><thead><tr><th>id</th><th>last seen</th><th>accepted</th><th>duplicate</th><th>refused</th><th>policy lag</th></tr></thead><tbody id="actors">"#, v.connected);
    for a in rows {
        let seen = a.last_seen.as_secs_f64();
        let class = if seen >= 30.0 { " class=\"bad\"" } else { "" };
        let refused: Vec<String> = a.stats.refused.iter().map(|(r, n)| format!("{} × {n}", r.to_ascii_lowercase())).collect();
        let lag = a.stats.last_lag.map_or_else(|| "–".to_string(), |l| l.to_string());
        let lag_class = if a.stats.last_lag.is_some_and(|l| l >= v.max_policy_lag) { " class=\"warn\"" } else { "" };
        let _ = write!(
            out,
            r#"<tr class="actor"><td>{}</td><td{class}>{} ago</td><td>{}</td><td>{}</td><td>{}</td><td{lag_class}>{lag}</td></tr>"#,
            escape(&a.id),
            age(seen),
            a.stats.accepted,
            a.stats.duplicates,
            if refused.is_empty() { "0".to_string() } else { escape(&refused.join(", ")) },
        );
    }
    out.push_str("</tbody></table>");
    if *total > rows.len() {
        let _ = write!(out, "<p>and {} more (the {} most recently heard from are listed)</p>", total - rows.len(), rows.len());
    }
}

fn versions_table(out: &mut String, v: &View) {
    let _ = write!(out, r#"<h2>policy versions (incarnation {:x})</h2><table><thead><tr><th>version</th><th>published</th><th>update s</th><th>samples</th></tr></thead><tbody>"#, v.incarnation);
    for n in &v.board.versions {
        let _ = write!(out, "<tr><td>{}</td><td>{} ago</td><td>{:.2}</td><td>{}</td></tr>", n.version, age(v.board.uptime_s - n.t_s), n.update_s, n.samples);
    }
    let kept: Vec<String> = v.checkpoints.iter().map(u64::to_string).collect();
    let _ = write!(out, r#"</tbody></table><p>checkpoints kept: <span id="checkpoints">{}</span></p>"#, if kept.is_empty() { "none yet".to_string() } else { kept.join(", ") });
}

fn evaluations_table(out: &mut String, b: &Snapshot) {
    out.push_str(r#"<h2>evaluations</h2><table><thead><tr><th>planner</th><th>N</th><th>episodes</th><th>Steps</th><th>Coverage</th><th>Mutual Overlap</th><th>when</th></tr></thead><tbody id="evaluations">"#);
    if let Some(g) = &b.greedy {
        let e = g.evaluation;
        let _ = write!(out, "<tr><td>training policy, update {} (greedy set)</td><td>3</td><td>–</td><td>{:.1}</td><td>{:.3}</td><td>–</td><td>latest</td></tr>", g.update, e.steps, e.coverage);
    }
    for ((planner, agents), r) in &b.service {
        let s = &r.summary;
        let _ = write!(
            out,
            "<tr><td>{}</td><td>{agents}</td><td>{}</td><td>{:.1} ± {:.1}</td><td>{:.3} ± {:.3}</td><td>{:.3} ± {:.3}</td><td>{} ago</td></tr>",
            escape(planner),
            r.episodes,
            s.steps.mean,
            s.steps.ci95,
            s.coverage.mean,
            s.coverage.ci95,
            s.mutual_overlap.mean,
            s.mutual_overlap.ci95,
            age(b.uptime_s - r.t_s)
        );
    }
    out.push_str("</tbody></table><p>Evaluation-service rows are the latest answer per planner and team size (any client's request).</p>");
}
