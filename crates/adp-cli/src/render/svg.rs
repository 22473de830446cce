//! The episode's timeline as a self-contained SVG figure.
//!
//! Two panels over the same axis of windows:
//!
//! - **motion δ** of each window (mm), with each threshold the rule compared it with (the
//!   rule names them, `adp_core::rule::Rule::thresholds`: `max` and `min` of the previous
//!   deltas, the EMA, the mean, …; one line style each, in the rule's order), over bands that show the state each window ran with (pruned or full); marks above a
//!   band say why a window was forced full (cold start, streak reset), and a cross marks a
//!   window whose input was invalid (no δ);
//! - **end-effector speed**: from the observed poses (m/s, by log time) when the log has
//!   them, else the commanded step length of each action (mm per step).
//!
//! [`PlotData`] collects what the figure needs as the replay goes (an observer); [`render`]
//! is a pure function from it to SVG text.

use std::fmt::Write as _;

use adp_core::{Reason, State, Threshold, Thresholds};
use adp_log::Event;
use adp_replay::{Observer, ObserverError, Record, Start};

/// One closed window: its δ and what it was compared with, and the decision it led to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowMark {
    /// The closed window.
    pub window: u64,
    /// Its δ (m); `None` for invalid input.
    pub delta: Option<f64>,
    /// The thresholds δ was compared with (m).
    pub thresholds: Thresholds,
    /// The state decided for the next window.
    pub next: State,
    /// Why.
    pub reason: Reason,
}

/// What the figure shows, collected during a replay.
#[derive(Debug, Clone, Default)]
pub struct PlotData {
    /// The figure's title.
    pub title: String,
    /// The line under it.
    pub subtitle: String,
    /// The rule's thresholds, in its order (one line each).
    pub thresholds: &'static [Threshold],
    /// State of window 1.
    pub initial: State,
    /// Closed windows, in order.
    pub windows: Vec<WindowMark>,
    /// Observed speed samples `(x in windows, m/s)`.
    pub pose_speed: Vec<(f64, f64)>,
    /// Commanded step lengths `(x in windows, m)`.
    pub step_length: Vec<(f64, f64)>,
    /// Windows opened by chunks.
    pub chunks: u64,
    mode: Option<adp_core::config::Source>,
    poses_only: Option<usize>,
    window_omega: usize,
    pose_in_window: usize,
    poses: u64,
    last_pose: Option<(u64, [f64; 3])>,
}

impl PlotData {
    /// An empty collection; [`Observer::start`] fills in the titles.
    pub fn new() -> Self {
        PlotData::default()
    }

    /// Windows shown: those that ran (a band each).
    pub fn windows_run(&self) -> u64 {
        let decided = self.windows.last().map(|w| w.window).unwrap_or(0);
        self.chunks.max(decided)
    }

    /// The state each window ran with, window 1 first.
    pub fn states(&self) -> Vec<State> {
        let n = self.windows_run() as usize;
        let mut states = vec![self.initial; n];
        for w in &self.windows {
            let next = w.window as usize; // 0-based index of window w + 1
            if next < n {
                states[next] = w.next;
            }
        }
        states
    }
}

impl Observer for PlotData {
    fn start(&mut self, start: &Start<'_>) -> Result<(), ObserverError> {
        let name = std::path::Path::new(start.label)
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_else(|| start.label.to_string());
        self.title = format!("ADP gate decisions: {name}");
        self.subtitle = format!("{}, {} mode", start.gate_label, start.mode);
        self.thresholds = start.gate.rule().thresholds();
        self.initial = start.initial;
        self.mode = Some(start.mode);
        self.poses_only = start.poses_only;
        Ok(())
    }

    fn event(&mut self, event: &Event) -> Result<(), ObserverError> {
        match event {
            Event::Chunk(c) => {
                self.chunks += 1;
                self.window_omega = c.actions.len().max(1);
                self.pose_in_window = 0;
                let base = (self.chunks - 1) as f64;
                let n = c.actions.len().max(1) as f64;
                for (k, a) in c.actions.iter().enumerate() {
                    let len = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
                    if len.is_finite() {
                        self.step_length.push((base + (k as f64 + 0.5) / n, len));
                    }
                }
            }
            Event::Pose(p) => {
                let x = match self.poses_only {
                    Some(omega) => self.poses as f64 / omega as f64,
                    None if self.chunks == 0 => 0.0,
                    None => {
                        self.pose_in_window += 1;
                        (self.chunks - 1) as f64
                            + self.pose_in_window.min(self.window_omega) as f64
                                / self.window_omega as f64
                    }
                };
                self.poses += 1;
                if let Some((t, q)) = self.last_pose {
                    let dt = p.log_time.saturating_sub(t) as f64 * 1e-9;
                    let d = ((p.position[0] - q[0]).powi(2)
                        + (p.position[1] - q[1]).powi(2)
                        + (p.position[2] - q[2]).powi(2))
                    .sqrt();
                    if dt > 0.0 && d.is_finite() {
                        self.pose_speed.push((x, d / dt));
                    }
                }
                if p.position.iter().all(|v| v.is_finite()) {
                    self.last_pose = Some((p.log_time, p.position));
                }
            }
            Event::Decision(_) => {}
        }
        Ok(())
    }

    fn record(&mut self, record: &Record) -> Result<(), ObserverError> {
        let d = &record.decision;
        self.windows.push(WindowMark {
            window: d.closed_window(),
            delta: d.delta,
            thresholds: d.thresholds,
            next: d.state,
            reason: d.reason,
        });
        if self.poses_only.is_some() {
            // Chunk-less logs: a window per decision.
            self.chunks = self.chunks.max(d.closed_window());
        }
        Ok(())
    }
}

/// A "nice" tick step (1, 2 or 5 × 10ⁿ) giving about `target` ticks over `span`.
pub fn nice_step(span: f64, target: usize) -> f64 {
    if !(span.is_finite() && span > 0.0) {
        return 1.0;
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let nice = if norm <= 1.0 {
        1.0
    } else if norm <= 2.0 {
        2.0
    } else if norm <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

/// Ticks from 0 to at least `max` with a nice step; returns `(ticks, top)`.
pub fn ticks(max: f64, target: usize) -> (Vec<f64>, f64) {
    let max = if max.is_finite() && max > 0.0 {
        max
    } else {
        1.0
    };
    let step = nice_step(max, target);
    let n = (max / step - 1e-9).ceil().max(1.0) as usize;
    let ticks = (0..=n).map(|i| i as f64 * step).collect();
    (ticks, n as f64 * step)
}

fn label(v: f64, step: f64) -> String {
    let digits = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    format!("{v:.digits$}")
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Colours of the figure.
mod colour {
    pub const PRUNED: &str = "#f3d9b1";
    pub const FULL: &str = "#e4ecf4";
    pub const DELTA: &str = "#1b3a5c";
    /// A rule's thresholds, in its order: colour and dash pattern.
    pub const THRESHOLDS: [(&str, &str); 4] = [
        ("#c0392b", "5 3"),
        ("#2a7f62", "2 2"),
        ("#b7950b", "8 3 2 3"),
        ("#7d3c98", "1 3"),
    ];
    pub const RESET: &str = "#8e44ad";
    pub const COLD: &str = "#5d6d7e";
    pub const INVALID: &str = "#d35400";
    pub const SPEED: &str = "#34495e";
    pub const GRID: &str = "#d5d8dc";
    pub const TEXT: &str = "#1c2833";
}

/// The line style of a rule's `i`-th threshold.
fn threshold_style(i: usize) -> (&'static str, &'static str) {
    colour::THRESHOLDS[i % colour::THRESHOLDS.len()]
}

struct Panel {
    left: f64,
    top: f64,
    width: f64,
    height: f64,
    x_max: f64,
    y_max: f64,
}

impl Panel {
    fn x(&self, v: f64) -> f64 {
        self.left + v / self.x_max * self.width
    }
    fn y(&self, v: f64) -> f64 {
        self.top + self.height - v / self.y_max * self.height
    }
}

fn polyline(points: &[(f64, f64)], style: &str) -> String {
    let mut s = String::from("<polyline fill=\"none\" ");
    s.push_str(style);
    s.push_str(" points=\"");
    for (x, y) in points {
        let _ = write!(s, "{x:.1},{y:.1} ");
    }
    s.push_str("\"/>\n");
    s
}

/// Horizontal steps over each window of a threshold, broken where it is absent.
fn steps(
    p: &Panel,
    data: &PlotData,
    pick: impl Fn(&WindowMark) -> Option<f64>,
) -> Vec<Vec<(f64, f64)>> {
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut last: Option<u64> = None;
    for w in &data.windows {
        match pick(w) {
            Some(v) if v.is_finite() => {
                if last != Some(w.window.wrapping_sub(1)) || runs.is_empty() {
                    runs.push(Vec::new());
                }
                if let Some(run) = runs.last_mut() {
                    let y = p.y(v.min(p.y_max) * 1.0);
                    run.push((p.x(w.window as f64 - 1.0), y));
                    run.push((p.x(w.window as f64), y));
                }
                last = Some(w.window);
            }
            _ => last = None,
        }
    }
    runs
}

/// The figure as SVG text.
pub fn render(data: &PlotData) -> String {
    const W: f64 = 960.0;
    const H: f64 = 620.0;
    let n = data.windows_run().max(1);
    let x_max = n as f64;
    let mm = 1000.0;
    let y1_peak = data
        .windows
        .iter()
        .flat_map(|w| {
            let named = data.thresholds.iter().map(|&t| w.thresholds.get(t));
            std::iter::once(w.delta).chain(named)
        })
        .flatten()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        * mm;
    let (y1_ticks, y1_top) = ticks(y1_peak * 1.05, 5);
    let (speed, speed_unit, speed_scale) = if !data.pose_speed.is_empty() {
        (&data.pose_speed, "EE speed (m/s)", 1.0)
    } else {
        (&data.step_length, "commanded step (mm)", mm)
    };
    let y2_peak = speed
        .iter()
        .map(|&(_, v)| v * speed_scale)
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let (y2_ticks, y2_top) = ticks(y2_peak * 1.05, 3);
    let top = Panel {
        left: 80.0,
        top: 96.0,
        width: 850.0,
        height: 300.0,
        x_max,
        y_max: y1_top,
    };
    let bottom = Panel {
        left: 80.0,
        top: 436.0,
        width: 850.0,
        height: 110.0,
        x_max,
        y_max: y2_top,
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\" \
         font-family=\"Helvetica, Arial, sans-serif\" font-size=\"12\" fill=\"{}\">",
        colour::TEXT
    );
    let _ = writeln!(s, "<title>{}</title>", esc(&data.title));
    let _ = writeln!(s, "<rect width=\"{W}\" height=\"{H}\" fill=\"#ffffff\"/>");
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"30\" font-size=\"17\" font-weight=\"bold\">{}</text>",
        top.left,
        esc(&data.title)
    );
    let states = data.states();
    let pruned = states.iter().filter(|s| s.is_pruned()).count();
    let gamma = if states.is_empty() {
        String::new()
    } else {
        format!(
            ", {} windows, pruned share γ = {:.2}",
            states.len(),
            pruned as f64 / states.len() as f64
        )
    };
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"50\" font-size=\"13\" fill=\"#566573\">{}{gamma}</text>",
        top.left,
        esc(&data.subtitle)
    );

    // Legend, one row under the title.
    let mut lx = top.left;
    let ly = 74.0;
    let mut legend = |s: &mut String, swatch: String, text: &str| {
        let _ = write!(s, "<g transform=\"translate({lx:.1},{ly})\">{swatch}");
        let _ = writeln!(s, "<text x=\"22\" y=\"4\">{}</text></g>", esc(text));
        lx += 30.0 + text.chars().count() as f64 * 6.4;
    };
    legend(
        &mut s,
        format!(
            "<rect x=\"0\" y=\"-7\" width=\"16\" height=\"12\" fill=\"{}\" stroke=\"#b9a27c\" stroke-width=\"0.5\"/>",
            colour::PRUNED
        ),
        "ran pruned",
    );
    legend(
        &mut s,
        format!(
            "<rect x=\"0\" y=\"-7\" width=\"16\" height=\"12\" fill=\"{}\" stroke=\"#9fb3c8\" stroke-width=\"0.5\"/>",
            colour::FULL
        ),
        "ran full",
    );
    legend(
        &mut s,
        format!(
            "<line x1=\"0\" y1=\"0\" x2=\"16\" y2=\"0\" stroke=\"{0}\" stroke-width=\"2\"/><circle cx=\"8\" cy=\"0\" r=\"3\" fill=\"{0}\"/>",
            colour::DELTA
        ),
        "δ of the window",
    );
    for (i, threshold) in data.thresholds.iter().enumerate() {
        let (colour, dash) = threshold_style(i);
        legend(
            &mut s,
            format!(
                "<line x1=\"0\" y1=\"0\" x2=\"16\" y2=\"0\" stroke=\"{colour}\" stroke-width=\"1.6\" stroke-dasharray=\"{dash}\"/>"
            ),
            threshold.meaning(),
        );
    }
    let has = |r: Reason| data.windows.iter().any(|w| w.reason == r);
    if has(Reason::StreakReset) {
        legend(
            &mut s,
            format!(
                "<path d=\"M3,-5 L13,-5 L8,4 Z\" fill=\"{}\"/>",
                colour::RESET
            ),
            "streak reset",
        );
    }
    if has(Reason::ColdStart) {
        legend(
            &mut s,
            format!(
                "<rect x=\"4\" y=\"-4\" width=\"8\" height=\"8\" transform=\"rotate(45 8 0)\" fill=\"{}\"/>",
                colour::COLD
            ),
            "cold start",
        );
    }
    if has(Reason::InvalidInput) {
        legend(
            &mut s,
            format!(
                "<path d=\"M3,-5 L13,5 M13,-5 L3,5\" stroke=\"{}\" stroke-width=\"2.2\"/>",
                colour::INVALID
            ),
            "invalid input",
        );
    }

    // Bands: the state each window ran with, behind both panels.
    for (i, st) in states.iter().enumerate() {
        let x0 = top.x(i as f64);
        let x1 = top.x(i as f64 + 1.0);
        let fill = if st.is_pruned() {
            colour::PRUNED
        } else {
            colour::FULL
        };
        for p in [&top, &bottom] {
            let _ = writeln!(
                s,
                "<rect x=\"{x0:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{fill}\"/>",
                p.top,
                (x1 - x0).max(0.0),
                p.height
            );
        }
    }

    // Grid and y axes.
    let y_axis = |s: &mut String, p: &Panel, ticks: &[f64], title: &str| {
        let step = if ticks.len() > 1 {
            ticks[1] - ticks[0]
        } else {
            1.0
        };
        for &t in ticks {
            let y = p.y(t);
            let _ = writeln!(
                s,
                "<line x1=\"{:.1}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"{}\" stroke-width=\"0.6\"/>",
                p.left,
                p.left + p.width,
                colour::GRID
            );
            let _ = writeln!(
                s,
                "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
                p.left - 6.0,
                y + 4.0,
                label(t, step)
            );
        }
        let cy = p.top + p.height / 2.0;
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{cy:.1}\" text-anchor=\"middle\" font-size=\"13\" transform=\"rotate(-90 {:.1} {cy:.1})\">{}</text>",
            p.left - 52.0,
            p.left - 52.0,
            esc(title)
        );
        let _ = writeln!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"#7f8c8d\" stroke-width=\"0.8\"/>",
            p.left, p.top, p.width, p.height
        );
    };
    y_axis(&mut s, &top, &y1_ticks, "motion δ (mm)");
    y_axis(&mut s, &bottom, &y2_ticks, speed_unit);

    // x axis: window numbers at window centres.
    let step = nice_step(x_max, 16).max(1.0);
    let mut k = step;
    let x_ticks_y = bottom.top + bottom.height;
    while k <= x_max + 1e-9 {
        let x = top.x(k - 0.5);
        let _ = writeln!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{x_ticks_y:.1}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#7f8c8d\"/>",
            x_ticks_y + 5.0
        );
        let _ = writeln!(
            s,
            "<text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            x_ticks_y + 18.0,
            k as u64
        );
        k += step;
    }
    let omega = if data.window_omega > 0 {
        format!(" (ω = {} actions each)", data.window_omega)
    } else if let Some(w) = data.poses_only {
        format!(" (ω = {w} steps each)")
    } else {
        String::new()
    };
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"13\">window{}</text>",
        top.left + top.width / 2.0,
        x_ticks_y + 38.0,
        esc(&omega)
    );

    // Thresholds.
    for (i, &threshold) in data.thresholds.iter().enumerate() {
        let (colour, dash) = threshold_style(i);
        for run in steps(&top, data, |w| w.thresholds.get(threshold).map(|v| v * mm)) {
            s.push_str(&polyline(
                &run,
                &format!(
                    "data-threshold=\"{}\" stroke=\"{colour}\" stroke-width=\"1.6\" stroke-dasharray=\"{dash}\"",
                    esc(threshold.name())
                ),
            ));
        }
    }

    // δ: a line through the window centres, broken at invalid windows.
    let mut run: Vec<(f64, f64)> = Vec::new();
    let mut runs = Vec::new();
    for w in &data.windows {
        match w.delta {
            Some(d) if d.is_finite() => {
                run.push((top.x(w.window as f64 - 0.5), top.y((d * mm).min(y1_top))))
            }
            _ => runs.push(std::mem::take(&mut run)),
        }
    }
    runs.push(run);
    for r in runs.iter().filter(|r| !r.is_empty()) {
        s.push_str(&polyline(
            r,
            &format!("stroke=\"{}\" stroke-width=\"1.8\"", colour::DELTA),
        ));
        for (x, y) in r {
            let _ = writeln!(
                s,
                "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"2.8\" fill=\"{}\"/>",
                colour::DELTA
            );
        }
    }

    // Marks: on the window a decision is for (reset, cold start), or on the window whose
    // input was invalid.
    for w in &data.windows {
        let decided = w.window as f64 + 0.5;
        match w.reason {
            Reason::StreakReset if decided < x_max => {
                let x = top.x(decided);
                let y = top.top + 4.0;
                let _ = writeln!(
                    s,
                    "<path d=\"M{:.1},{y:.1} L{:.1},{y:.1} L{x:.1},{:.1} Z\" fill=\"{}\"><title>window {}: streak reset</title></path>",
                    x - 5.0,
                    x + 5.0,
                    y + 9.0,
                    colour::RESET,
                    w.window + 1
                );
            }
            Reason::ColdStart if decided < x_max => {
                let x = top.x(decided);
                let y = top.top + 9.0;
                let _ = writeln!(
                    s,
                    "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"8\" height=\"8\" transform=\"rotate(45 {x:.1} {y:.1})\" fill=\"{}\"><title>window {}: cold start</title></rect>",
                    x - 4.0,
                    y - 4.0,
                    colour::COLD,
                    w.window + 1
                );
            }
            Reason::InvalidInput => {
                let x = top.x(w.window as f64 - 0.5);
                let y = top.y(0.0) - 8.0;
                let _ = writeln!(
                    s,
                    "<path d=\"M{:.1},{:.1} L{:.1},{:.1} M{:.1},{:.1} L{:.1},{:.1}\" stroke=\"{}\" stroke-width=\"2.2\"><title>window {}: invalid input</title></path>",
                    x - 5.0,
                    y - 5.0,
                    x + 5.0,
                    y + 5.0,
                    x + 5.0,
                    y - 5.0,
                    x - 5.0,
                    y + 5.0,
                    colour::INVALID,
                    w.window
                );
            }
            _ => {}
        }
    }
    // Window 1 under cold start is full by the gate's construction: mark it too.
    if data
        .windows
        .first()
        .is_some_and(|w| w.reason == Reason::ColdStart)
    {
        let x = top.x(0.5);
        let y = top.top + 9.0;
        let _ = writeln!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"8\" height=\"8\" transform=\"rotate(45 {x:.1} {y:.1})\" fill=\"{}\"/>",
            x - 4.0,
            y - 4.0,
            colour::COLD
        );
    }

    // Speed.
    let pts: Vec<(f64, f64)> = speed
        .iter()
        .filter(|(_, v)| v.is_finite())
        .map(|&(x, v)| {
            (
                bottom.x(x.min(x_max)),
                bottom.y((v * speed_scale).min(y2_top)),
            )
        })
        .collect();
    if !pts.is_empty() {
        let mut area = format!(
            "<path fill=\"{}\" fill-opacity=\"0.18\" d=\"M{:.1},{:.1}",
            colour::SPEED,
            pts[0].0,
            bottom.y(0.0)
        );
        for (x, y) in &pts {
            let _ = write!(area, " L{x:.1},{y:.1}");
        }
        let _ = writeln!(
            area,
            " L{:.1},{:.1} Z\"/>",
            pts[pts.len() - 1].0,
            bottom.y(0.0)
        );
        s.push_str(&area);
        s.push_str(&polyline(
            &pts,
            &format!("stroke=\"{}\" stroke-width=\"1.3\"", colour::SPEED),
        ));
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" fill=\"#566573\">Bands: the vision state each \
         window ran with. The δ of window i, against the thresholds drawn over it, decides the state of \
         window i + 1.</text>",
        top.left,
        H - 14.0
    );
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_ticks() {
        assert_eq!(nice_step(10.0, 5), 2.0);
        assert_eq!(nice_step(0.9, 3), 0.5);
        let (t, top) = ticks(17.3, 5);
        assert_eq!(top, 20.0);
        assert_eq!(t, [0.0, 5.0, 10.0, 15.0, 20.0]);
        let (t, top) = ticks(0.0, 5);
        assert_eq!((t.len(), top), (6, 1.0));
        assert_eq!(label(0.25, 0.05), "0.25");
        assert_eq!(label(20.0, 5.0), "20");
    }

    #[test]
    fn renders_a_self_contained_figure() {
        let mut data = PlotData {
            title: "t <&>".into(),
            subtitle: "s".into(),
            thresholds: &[Threshold::Max, Threshold::Min],
            chunks: 4,
            ..PlotData::default()
        };
        data.window_omega = 8;
        for (i, (d, reason, next)) in [
            (Some(0.01), Reason::InsufficientHistory, State::Full),
            (Some(0.02), Reason::Above, State::Pruned),
            (None, Reason::InvalidInput, State::Full),
            (Some(0.03), Reason::StreakReset, State::Full),
        ]
        .into_iter()
        .enumerate()
        {
            data.windows.push(WindowMark {
                window: i as u64 + 1,
                delta: d,
                thresholds: Thresholds::default()
                    .with(Threshold::Max, 0.015)
                    .with(Threshold::Min, 0.005),
                next,
                reason,
            });
        }
        data.pose_speed = vec![(0.5, 0.1), (1.5, 0.2)];
        let svg = render(&data);
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("t &lt;&amp;&gt;"));
        assert!(svg.contains("invalid input"));
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        assert_eq!(
            data.states(),
            [State::Full, State::Full, State::Pruned, State::Full]
        );
    }
}
