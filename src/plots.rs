//! Run-folder plots (SVG, via plotters): the trajectory map and the formation errors over time.
//!
//! Both plots are rendered into an in-memory string first and written with one
//! `std::fs::write`, so a failed render never leaves a half-written file and every I/O
//! error carries the target path. Text is emitted as native SVG `<text>` elements: the
//! plotters SVG backend never rasterises glyphs, and without the `ttf`/`ab_glyph`
//! features plotters sizes labels with a built-in width estimate, so no font crate is
//! needed.

use shoal_core::analysis::{median_and_worst, FleetErrors};
use std::borrow::Cow;
use std::path::Path;

use anyhow::Context;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

/// One vehicle's track in local metres (east, north). `desired` is the follower's desired track (its slot), empty for a leader.
///
/// The points are borrowed where the caller keeps them (a fleet's tracks are tens of
/// megabytes: a copy would be the run's peak of memory).
pub struct Track<'a> {
    pub id: String,
    pub points: Cow<'a, [(f64, f64)]>,
    pub desired: Vec<(f64, f64)>,
}

/// One follower's formation errors against time: t in seconds, ex/ey in metres (same length).
pub struct ErrorSeries {
    pub id: String,
    pub t: Vec<f64>,
    pub ex: Vec<f64>,
    pub ey: Vec<f64>,
}

/// Fixed colour cycle (Tableau 10): a constant table rather than a generated palette keeps
/// the output byte-stable and the colours distinguishable for the handful of vehicles a
/// formation has.
const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

const FONT: &str = "sans-serif";
const TITLE_SIZE: u32 = 24;
const LABEL_SIZE: u32 = 16;
/// Outer margin of each chart, in pixels.
const MARGIN_PX: u32 = 12;
/// Fraction of the data span added on each side so lines do not touch the frame.
const PAD_FRACTION: f64 = 0.05;

/// A polyline in plot coordinates.
type Pts = Vec<(f64, f64)>;

/// Above this many vehicles a plot stops naming each one in a legend: the trajectory
/// labels each track at its start and leaves out the desired tracks, and the error
/// plot shows the fleet's median and worst error at each instant instead of every
/// follower's (the run's analysis keeps no more for a fleet).
pub use shoal_core::analysis::MAX_NAMED;

fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

/// What a run adds to its plots beyond the tracks and errors: the leaders' waypoints,
/// the scripted outages' time windows, and per track (in the tracks' order) the
/// stretches of it during an outage of its leader's link and the points where a fix
/// from its leader reached it.
#[derive(Debug, Clone, Default)]
pub struct Marks {
    pub waypoints: Vec<(f64, f64)>,
    pub outage_windows: Vec<(f64, f64)>,
    pub outage_stretches: Vec<Vec<Vec<(f64, f64)>>>,
    pub fixes: Vec<Vec<(f64, f64)>>,
}

/// Renders the trajectory map (800x800, equal metres per pixel on both axes) to `path`.
pub fn trajectory_svg(path: &Path, title: &str, tracks: &[Track]) -> anyhow::Result<()> {
    trajectory_svg_marked(path, title, tracks, &Marks::default())
}

/// [`trajectory_svg`] with the run's waypoints (black crosses), outage stretches (grey
/// bands under the tracks) and fixes (dots on the tracks; not for a fleet, where they
/// would hide the tracks).
pub fn trajectory_svg_marked(
    path: &Path,
    title: &str,
    tracks: &[Track],
    marks: &Marks,
) -> anyhow::Result<()> {
    let svg = render_trajectory(title, tracks, marks)
        .with_context(|| format!("rendering trajectory plot {}", path.display()))?;
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}

/// Renders the formation errors (900x600, ex over ey sharing the time axis) to `path`.
pub fn errors_svg(path: &Path, title: &str, series: &[ErrorSeries]) -> anyhow::Result<()> {
    errors_svg_shaded(path, title, series, &[])
}

/// [`errors_svg`] with the time windows `outages` shaded grey.
pub fn errors_svg_shaded(
    path: &Path,
    title: &str,
    series: &[ErrorSeries],
    outages: &[(f64, f64)],
) -> anyhow::Result<()> {
    let svg = render_errors(title, series, outages)
        .with_context(|| format!("rendering error plot {}", path.display()))?;
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}

/// Renders a fleet's errors (see [`FleetErrors`]) as [`errors_svg`] does for more than
/// [`MAX_NAMED`] followers, with the time windows `outages` shaded.
pub fn fleet_errors_svg(
    path: &Path,
    title: &str,
    fleet: &FleetErrors,
    outages: &[(f64, f64)],
) -> anyhow::Result<()> {
    let svg = render_fleet_errors(title, fleet, outages)
        .with_context(|| format!("rendering error plot {}", path.display()))?;
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}

/// The grey of outages, in both plots.
const OUTAGE_GREY: RGBColor = RGBColor(120, 120, 120);

/// Plotters reports errors generic over the backend; flattening them to text keeps the
/// `anyhow` conversion independent of plotters' exact error bounds.
fn plot_err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotters: {e}")
}

/// Points with a NaN or infinite coordinate would map to nonsense pixels; a logged run
/// may contain them (e.g. before a fix), so they are dropped rather than trusted.
fn finite_points(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    finite(points).into_owned()
}

/// `points` without its non-finite ones, borrowed when every one is finite.
fn finite(points: &[(f64, f64)]) -> Cow<'_, [(f64, f64)]> {
    let ok = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
    if points.iter().all(ok) {
        Cow::Borrowed(points)
    } else {
        Cow::Owned(points.iter().copied().filter(ok).collect())
    }
}

/// Min/max of the finite values, `None` if there are none.
fn bounds(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Turns raw data bounds into a drawable axis range: a missing or zero-width range
/// becomes ±1 m around its centre (plotters cannot place ticks on an empty interval),
/// and a small pad is added so the data does not sit on the frame.
fn axis_range(b: Option<(f64, f64)>) -> (f64, f64) {
    let (lo, hi) = b.unwrap_or((0.0, 0.0));
    let (lo, hi) = if hi - lo > 0.0 {
        (lo, hi)
    } else {
        (lo - 1.0, hi + 1.0)
    };
    let pad = (hi - lo) * PAD_FRACTION;
    let (lo, hi) = (lo - pad, hi + pad);
    // Extreme magnitudes can overflow the span to infinity; fall back rather than panic.
    if lo.is_finite() && hi.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (-1.0, 1.0)
    }
}

/// Widens whichever range has fewer metres per pixel around its centre so that both axes
/// end up with the same scale (`px_*` is the pixel extent the range is mapped onto).
fn equalise(x: (f64, f64), y: (f64, f64), px_x: f64, px_y: f64) -> ((f64, f64), (f64, f64)) {
    let per_px = ((x.1 - x.0) / px_x).max((y.1 - y.0) / px_y);
    let widen = |r: (f64, f64), px: f64| {
        let centre = 0.5 * (r.0 + r.1);
        let half = 0.5 * per_px * px;
        (centre - half, centre + half)
    };
    (widen(x, px_x), widen(y, px_y))
}

/// Tick text in plotters' own float style, except that float noise around zero (a key
/// point of -1e-17) is snapped to zero: the default formatter would print it as "-0.0".
fn tick_label(v: f64, span: f64) -> String {
    let v = if v.abs() <= span.abs() * 1e-9 { 0.0 } else { v };
    <RangedCoordf64 as ValueFormatter<f64>>::format(&v)
}

fn render_trajectory(title: &str, tracks: &[Track], marks: &Marks) -> anyhow::Result<String> {
    const SIZE: (u32, u32) = (800, 800);
    const X_LABEL_PX: u32 = 50;
    const Y_LABEL_PX: u32 = 70;

    let cleaned: Vec<Track> = tracks
        .iter()
        .map(|t| Track {
            id: t.id.clone(),
            points: finite(&t.points),
            desired: finite_points(&t.desired),
        })
        .collect();
    let waypoints = finite_points(&marks.waypoints);
    let all = cleaned
        .iter()
        .flat_map(|t| t.points.iter().chain(t.desired.iter()).copied())
        .chain(waypoints.iter().copied());
    let xs = bounds(all.clone().map(|(x, _)| x));
    let ys = bounds(all.map(|(_, y)| y));

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        // Titling the area ourselves (instead of ChartBuilder::caption) lets us know the
        // exact pixel size of the plotting area before choosing the ranges.
        let area = root.titled(title, (FONT, TITLE_SIZE)).map_err(plot_err)?;
        let (w, h) = area.dim_in_pixel();
        // Mirrors ChartBuilder's layout: margins on all sides, label areas left and bottom,
        // and plotters maps the range onto (extent - 1) pixels.
        let px_x = f64::from(w.saturating_sub(2 * MARGIN_PX + Y_LABEL_PX).max(2) - 1);
        let px_y = f64::from(h.saturating_sub(2 * MARGIN_PX + X_LABEL_PX).max(2) - 1);
        let ((x0, x1), (y0, y1)) = equalise(axis_range(xs), axis_range(ys), px_x, px_y);

        let mut chart = ChartBuilder::on(&area)
            .margin(MARGIN_PX)
            .x_label_area_size(X_LABEL_PX)
            .y_label_area_size(Y_LABEL_PX)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_label_formatter(&|v| tick_label(*v, x1 - x0))
            .y_label_formatter(&|v| tick_label(*v, y1 - y0))
            .x_desc("east (m)")
            .y_desc("north (m)")
            .label_style((FONT, 13))
            .axis_desc_style((FONT, LABEL_SIZE))
            .light_line_style(BLACK.mix(0.05))
            .bold_line_style(BLACK.mix(0.15))
            .draw()
            .map_err(plot_err)?;

        let mut labelled = false;
        let named = cleaned.len() <= MAX_NAMED;
        // Outage stretches first, as grey bands the tracks are drawn over.
        let band = OUTAGE_GREY
            .mix(0.35)
            .stroke_width(if named { 9 } else { 6 });
        let mut outage_named = false;
        let mut fixes_named = false;
        for stretch in marks.outage_stretches.iter().flatten() {
            let pts = finite_points(stretch);
            if pts.is_empty() {
                continue;
            }
            let anno = chart
                .draw_series(LineSeries::new(pts, band))
                .map_err(plot_err)?;
            if named && !outage_named {
                anno.label("outage")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], band));
                outage_named = true;
                labelled = true;
            }
        }
        if !waypoints.is_empty() {
            let anno = chart
                .draw_series(
                    waypoints
                        .iter()
                        .map(|&p| Cross::new(p, 6, BLACK.stroke_width(2))),
                )
                .map_err(plot_err)?;
            if named {
                anno.label("waypoint")
                    .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
                labelled = true;
            }
        }
        for (
            i,
            Track {
                id,
                points,
                desired,
            },
        ) in cleaned.iter().enumerate()
        {
            let c = colour(i);
            if !named {
                // A fleet: each track in its colour, named at its start; no legend and
                // no desired tracks, which would hide the tracks themselves.
                if !points.is_empty() {
                    // At most about 2000 points a track: an 800-pixel map shows no more.
                    let every = points.len().div_ceil(2000).max(1);
                    let thin = points.iter().step_by(every).chain(points.last()).copied();
                    chart
                        .draw_series(LineSeries::new(thin, c.stroke_width(1)))
                        .map_err(plot_err)?;
                    chart
                        .draw_series([
                            Circle::new(points[0], 3, c.filled()).into_dyn(),
                            Text::new(id.clone(), points[0], (FONT, 10).into_font().color(&c))
                                .into_dyn(),
                        ])
                        .map_err(plot_err)?;
                }
                continue;
            }
            // Desired track first so the actual track is drawn on top of it.
            if !desired.is_empty() {
                // Dashed, thinner and half-transparent: clearly the reference, not the vehicle.
                let style = c.mix(0.7).stroke_width(1);
                chart
                    .draw_series(DashedLineSeries::new(desired.iter().copied(), 6, 4, style))
                    .map_err(plot_err)?
                    .label(format!("{id} desired"))
                    .legend(move |(x, y)| {
                        // Two short strokes stand in for the dash pattern in the legend.
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (8, 0)], style)
                            + PathElement::new(vec![(12, 0), (20, 0)], style)
                    });
                labelled = true;
            }
            if !points.is_empty() {
                let style = c.stroke_width(2);
                chart
                    .draw_series(LineSeries::new(points.iter().copied(), style))
                    .map_err(plot_err)?
                    .label(id.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                labelled = true;
                chart
                    .draw_series(std::iter::once(Circle::new(points[0], 4, c.filled())))
                    .map_err(plot_err)?;
            }
            if let Some(fixes) = marks.fixes.get(i) {
                let fixes = finite_points(fixes);
                if !fixes.is_empty() {
                    let dot = BLACK.filled();
                    let anno = chart
                        .draw_series(fixes.into_iter().map(|p| Circle::new(p, 3, dot)))
                        .map_err(plot_err)?;
                    if !fixes_named {
                        anno.label("fix received")
                            .legend(move |(x, y)| Circle::new((x + 10, y), 3, dot));
                        fixes_named = true;
                    }
                }
            }
        }
        if labelled {
            draw_legend(&mut chart)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw_legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .draw()
        .map_err(plot_err)
}

/// One follower's samples for one panel, keeping only instants where both t and the value
/// are finite; `zip` also tolerates mismatched lengths instead of indexing past the end.
fn panel_points(t: &[f64], v: &[f64]) -> Pts {
    finite_points(&t.iter().copied().zip(v.iter().copied()).collect::<Vec<_>>())
}

/// The fleet's median and worst (largest in magnitude, with its sign) of each axis at
/// each instant of `series` (which share their instants, as a run's followers do).
fn fleet_summary(series: &[ErrorSeries]) -> FleetErrors {
    let n = series
        .iter()
        .map(|s| s.t.len().min(s.ex.len()).min(s.ey.len()))
        .min()
        .unwrap_or(0);
    let mut f = FleetErrors {
        followers: series.len(),
        t_s: series.first().map_or(Vec::new(), |s| s.t[..n].to_vec()),
        ..Default::default()
    };
    let mut at = Vec::with_capacity(series.len());
    for k in 0..n {
        at.clear();
        at.extend(series.iter().map(|s| s.ex[k]));
        let (m, w) = median_and_worst(&mut at);
        f.ex_median.push(m);
        f.ex_worst.push(w);
        at.clear();
        at.extend(series.iter().map(|s| s.ey[k]));
        let (m, w) = median_and_worst(&mut at);
        f.ey_median.push(m);
        f.ey_worst.push(w);
    }
    f
}

/// A fleet's errors: the median and the worst follower at each instant, per axis.
fn render_fleet_errors(
    title: &str,
    f: &FleetErrors,
    outages: &[(f64, f64)],
) -> anyhow::Result<String> {
    // At most about 3000 instants: a 900-pixel plot shows no more.
    let every = f.t_s.len().div_ceil(3000).max(1);
    let thin = |v: &[f64]| v.iter().step_by(every).copied().collect::<Vec<f64>>();
    let count = f.followers;
    let merged = [
        ErrorSeries {
            t: thin(&f.t_s),
            ex: thin(&f.ex_median),
            ey: thin(&f.ey_median),
            id: format!("median of {count}"),
        },
        ErrorSeries {
            t: thin(&f.t_s),
            ex: thin(&f.ex_worst),
            ey: thin(&f.ey_worst),
            id: format!("worst of {count}"),
        },
    ];
    render_errors(title, &merged, outages)
}

fn render_errors(
    title: &str,
    series: &[ErrorSeries],
    outages: &[(f64, f64)],
) -> anyhow::Result<String> {
    const SIZE: (u32, u32) = (900, 600);
    if series.len() > MAX_NAMED {
        return render_fleet_errors(title, &fleet_summary(series), outages);
    }

    let ex: Vec<Pts> = series.iter().map(|s| panel_points(&s.t, &s.ex)).collect();
    let ey: Vec<Pts> = series.iter().map(|s| panel_points(&s.t, &s.ey)).collect();
    // One time range for both panels so they line up vertically.
    let t_range = axis_range(bounds(
        ex.iter().chain(ey.iter()).flatten().map(|(t, _)| *t),
    ));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let area = root.titled(title, (FONT, TITLE_SIZE)).map_err(plot_err)?;
        let (_, h) = area.dim_in_pixel();
        // The bottom panel also carries the "time (s)" description, so it gets that much
        // extra height to keep the two plotting areas about the same size.
        let (top, bottom) = area.split_vertically(h.saturating_sub(20) / 2);
        // The top panel carries the legend, the bottom one names the shared time axis.
        draw_panel(&top, series, &ex, "ex (m)", t_range, true, outages)?;
        draw_panel(&bottom, series, &ey, "ey (m)", t_range, false, outages)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// Draws one error panel. `top` selects the legend (top panel only; colours match below)
/// versus the "time (s)" description (bottom panel only), since both panels share the axis.
fn draw_panel(
    panel: &DrawingArea<SVGBackend<'_>, Shift>,
    series: &[ErrorSeries],
    data: &[Pts],
    y_desc: &str,
    t_range: (f64, f64),
    top: bool,
    outages: &[(f64, f64)],
) -> anyhow::Result<()> {
    const Y_LABEL_PX: u32 = 70;
    // The bottom panel needs room for the axis description under the tick labels.
    let x_label_px = if top { 25 } else { 45 };
    let with_legend = top;
    // Zero is always included: the zero line is the reference the eye compares against.
    let (v0, v1) = axis_range(bounds(data.iter().flatten().map(|(_, v)| *v).chain([0.0])));
    let mut chart = ChartBuilder::on(panel)
        .margin(MARGIN_PX)
        .x_label_area_size(x_label_px)
        .y_label_area_size(Y_LABEL_PX)
        .build_cartesian_2d(t_range.0..t_range.1, v0..v1)
        .map_err(plot_err)?;
    let mut mesh = chart.configure_mesh();
    let t_span = t_range.1 - t_range.0;
    let t_fmt = |v: &f64| tick_label(*v, t_span);
    let v_fmt = |v: &f64| tick_label(*v, v1 - v0);
    mesh.x_label_formatter(&t_fmt)
        .y_label_formatter(&v_fmt)
        .y_desc(y_desc)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, LABEL_SIZE))
        .light_line_style(BLACK.mix(0.05))
        .bold_line_style(BLACK.mix(0.15));
    if !with_legend {
        // Only the bottom panel names the shared axis.
        mesh.x_desc("time (s)");
    }
    mesh.draw().map_err(plot_err)?;

    let mut labelled = false;
    // Outages first, as grey bands the errors are drawn over.
    let shade = OUTAGE_GREY.mix(0.18).filled();
    let windows: Vec<(f64, f64)> = outages
        .iter()
        .map(|&(a, b)| (a.max(t_range.0), b.min(t_range.1)))
        .filter(|(a, b)| a.is_finite() && b.is_finite() && b > a)
        .collect();
    if !windows.is_empty() {
        let anno = chart
            .draw_series(
                windows
                    .iter()
                    .map(|&(a, b)| Rectangle::new([(a, v0), (b, v1)], shade)),
            )
            .map_err(plot_err)?;
        if with_legend {
            anno.label("outage")
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], shade));
            labelled = true;
        }
    }
    chart
        .draw_series(LineSeries::new(
            [(t_range.0, 0.0), (t_range.1, 0.0)],
            BLACK.mix(0.6).stroke_width(1),
        ))
        .map_err(plot_err)?;
    for (i, (s, points)) in series.iter().zip(data.iter()).enumerate() {
        if points.is_empty() {
            continue;
        }
        let style = colour(i).stroke_width(2);
        let anno = chart
            .draw_series(LineSeries::new(points.iter().copied(), style))
            .map_err(plot_err)?;
        // The legend lives in the top panel only; the colours match below.
        if with_legend {
            anno.label(s.id.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            labelled = true;
        }
    }
    if labelled {
        draw_legend(&mut chart)?;
    }
    Ok(())
}

/// One line of the sweep plot: per x value (an index into the x values) the mean, p5
/// and p95 of the metric.
pub struct SweepLine {
    pub label: String,
    pub points: Vec<(usize, f64, f64, f64)>,
}

/// Renders `shoal sweep`'s plot (900x600) to `path`: each line's mean against the
/// first swept key (its values at their numbers if all are numbers, else evenly spaced
/// and named), with a p5-p95 band and error bars.
pub fn sweep_svg(
    path: &Path,
    title: &str,
    x_desc: &str,
    x_labels: &[String],
    x_numeric: Option<&[f64]>,
    lines: &[SweepLine],
) -> anyhow::Result<()> {
    let svg = render_sweep(title, x_desc, x_labels, x_numeric, lines)
        .with_context(|| format!("rendering sweep plot {}", path.display()))?;
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}

fn render_sweep(
    title: &str,
    x_desc: &str,
    x_labels: &[String],
    x_numeric: Option<&[f64]>,
    lines: &[SweepLine],
) -> anyhow::Result<String> {
    const SIZE: (u32, u32) = (900, 600);
    let x_of = |i: usize| x_numeric.map_or(i as f64, |xs| xs[i]);
    let (x0, x1) = match x_numeric {
        Some(xs) => axis_range(bounds(xs.iter().copied())),
        // Named values sit at 0, 1, ...; half a step of room on each side.
        None => (-0.5, x_labels.len().max(1) as f64 - 0.5),
    };
    let ys = lines
        .iter()
        .flat_map(|l| l.points.iter())
        .flat_map(|&(_, m, lo, hi)| [m, lo, hi])
        .chain([0.0]);
    let (y0, y1) = axis_range(bounds(ys));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let area = root.titled(title, (FONT, 20)).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(MARGIN_PX)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err)?;
        let named = |v: &f64| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < x_labels.len() {
                x_labels[i as usize].clone()
            } else {
                String::new()
            }
        };
        let numeric = |v: &f64| tick_label(*v, x1 - x0);
        let mut mesh = chart.configure_mesh();
        if x_numeric.is_some() {
            mesh.x_label_formatter(&numeric);
        } else {
            // Enough ticks that every whole position gets one; the others are blank.
            mesh.x_labels(4 * x_labels.len() + 1)
                .x_label_formatter(&named);
        }
        mesh.y_label_formatter(&|v| tick_label(*v, y1 - y0))
            .x_desc(x_desc)
            .y_desc("rms_error_m (m)")
            .label_style((FONT, 13))
            .axis_desc_style((FONT, LABEL_SIZE))
            .light_line_style(BLACK.mix(0.05))
            .bold_line_style(BLACK.mix(0.15))
            .draw()
            .map_err(plot_err)?;
        for (k, l) in lines.iter().enumerate() {
            let c = colour(k);
            let mut pts: Vec<(f64, f64, f64, f64)> = l
                .points
                .iter()
                .map(|&(i, m, lo, hi)| (x_of(i), m, lo, hi))
                .filter(|p| {
                    p.0.is_finite() && p.1.is_finite() && p.2.is_finite() && p.3.is_finite()
                })
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            if pts.len() > 1 {
                let band: Vec<(f64, f64)> = pts
                    .iter()
                    .map(|p| (p.0, p.3))
                    .chain(pts.iter().rev().map(|p| (p.0, p.2)))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(band, c.mix(0.12).filled())))
                    .map_err(plot_err)?;
            }
            let bar = c.mix(0.6).stroke_width(1);
            chart
                .draw_series(
                    pts.iter()
                        .map(|p| PathElement::new(vec![(p.0, p.2), (p.0, p.3)], bar)),
                )
                .map_err(plot_err)?;
            let style = c.stroke_width(2);
            chart
                .draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), style))
                .map_err(plot_err)?
                .label(l.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            chart
                .draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 3, c.filled())))
                .map_err(plot_err)?;
        }
        if !lines.is_empty() {
            draw_legend(&mut chart)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// Removes the directory even when an assertion fails, so reruns start clean.
    struct TempDir(PathBuf);
    impl TempDir {
        fn new(tag: &str) -> Self {
            let dir =
                std::env::temp_dir().join(format!("shoal-plots-{tag}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).expect("create temp dir");
            TempDir(dir)
        }
    }
    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn tracks() -> Vec<Track<'static>> {
        let leader: Vec<(f64, f64)> = (0..50)
            .map(|i| (f64::from(i) * 2.0, (f64::from(i) * 0.1).sin() * 5.0))
            .collect();
        let follower: Vec<(f64, f64)> = leader.iter().map(|(x, y)| (x - 8.0, y - 11.0)).collect();
        let slot: Vec<(f64, f64)> = leader.iter().map(|(x, y)| (x - 10.0, y - 10.0)).collect();
        vec![
            Track {
                id: "leader-a".into(),
                points: leader.into(),
                desired: vec![],
            },
            Track {
                id: "follower-b".into(),
                points: follower.into(),
                desired: slot,
            },
        ]
    }

    fn errors() -> Vec<ErrorSeries> {
        let t: Vec<f64> = (0..100).map(|i| f64::from(i) * 0.5).collect();
        let ex = t.iter().map(|t| 3.0 * (-t / 10.0).exp()).collect();
        let ey = t
            .iter()
            .map(|t| -2.0 * (-t / 8.0).exp() * t.cos())
            .collect();
        vec![ErrorSeries {
            id: "follower-b".into(),
            t,
            ex,
            ey,
        }]
    }

    fn read(path: &Path) -> String {
        std::fs::read_to_string(path).expect("plot file exists")
    }

    #[test]
    fn plots_render_labels_series_and_are_deterministic() {
        let dir = TempDir::new("render");
        let traj = dir.0.join("trajectory.svg");
        let errs = dir.0.join("errors.svg");
        trajectory_svg(&traj, "run 1", &tracks()).unwrap();
        errors_svg(&errs, "run 1 errors", &errors()).unwrap();

        let t = read(&traj);
        assert!(t.starts_with("<svg"), "{}", &t[..t.len().min(80)]);
        for needle in [
            "east (m)",
            "north (m)",
            "run 1",
            "leader-a",
            "follower-b",
            "follower-b desired",
        ] {
            assert!(t.contains(needle), "trajectory svg lacks {needle:?}");
        }
        assert!(t.contains("width=\"800\"") && t.contains("height=\"800\""));

        let e = read(&errs);
        assert!(e.starts_with("<svg"));
        for needle in ["time (s)", "ex (m)", "ey (m)", "follower-b", "run 1 errors"] {
            assert!(e.contains(needle), "errors svg lacks {needle:?}");
        }
        assert!(e.contains("width=\"900\"") && e.contains("height=\"600\""));

        // Second render of the same input must match byte for byte.
        let traj2 = dir.0.join("trajectory2.svg");
        let errs2 = dir.0.join("errors2.svg");
        trajectory_svg(&traj2, "run 1", &tracks()).unwrap();
        errors_svg(&errs2, "run 1 errors", &errors()).unwrap();
        assert_eq!(
            std::fs::read(&traj).unwrap(),
            std::fs::read(&traj2).unwrap()
        );
        assert_eq!(
            std::fs::read(&errs).unwrap(),
            std::fs::read(&errs2).unwrap()
        );
    }

    #[test]
    fn outages_waypoints_and_fixes_are_marked() {
        let dir = TempDir::new("marks");
        let marks = Marks {
            waypoints: vec![(300.0, 0.0), (300.0, 200.0)],
            outage_windows: vec![(20.0, 30.0), (60.0, 100.0)],
            outage_stretches: vec![vec![], vec![vec![(10.0, 5.0), (40.0, 5.0)]]],
            fixes: vec![vec![], vec![(20.0, 5.0), (50.0, 6.0)]],
        };
        let traj = dir.0.join("t.svg");
        trajectory_svg_marked(&traj, "marked", &tracks(), &marks).unwrap();
        let svg = read(&traj);
        for label in ["outage", "waypoint", "fix received"] {
            assert!(
                svg.contains(&format!(">\n{label}\n<")),
                "{label} in the legend"
            );
        }
        // Without marks, none of it.
        let plain = dir.0.join("p.svg");
        trajectory_svg(&plain, "marked", &tracks()).unwrap();
        assert!(!read(&plain).contains(">\noutage\n<"));
        assert!(svg.len() > read(&plain).len());
        let errs = dir.0.join("e.svg");
        errors_svg_shaded(&errs, "marked", &errors(), &marks.outage_windows).unwrap();
        let e = read(&errs);
        assert!(e.contains(">\noutage\n<"));
        // One shaded band per panel (the second window is past the run's end), and the
        // legend's swatch.
        let grey = "fill=\"#787878\"";
        assert_eq!(e.matches(grey).count(), 3, "{}", e.matches(grey).count());
    }

    #[test]
    fn plots_survive_empty_and_degenerate_input() {
        let dir = TempDir::new("degenerate");
        trajectory_svg(&dir.0.join("t0.svg"), "empty", &[]).unwrap();
        errors_svg(&dir.0.join("e0.svg"), "empty", &[]).unwrap();

        let still = vec![
            Track {
                id: "a".into(),
                points: vec![(5.0, 5.0)].into(),
                desired: vec![(5.0, 5.0)],
            },
            Track {
                id: "b".into(),
                points: vec![].into(),
                desired: vec![],
            },
            Track {
                id: "c".into(),
                points: vec![(f64::NAN, 1.0), (5.0, 5.0)].into(),
                desired: vec![],
            },
        ];
        trajectory_svg(&dir.0.join("t1.svg"), "still", &still).unwrap();
        assert!(read(&dir.0.join("t1.svg")).contains("east (m)"));

        let flat = vec![
            ErrorSeries {
                id: "f".into(),
                t: vec![1.0],
                ex: vec![0.0],
                ey: vec![0.0],
            },
            // Mismatched lengths and non-finite samples must not panic either.
            ErrorSeries {
                id: "g".into(),
                t: vec![1.0, 2.0, 3.0],
                ex: vec![f64::INFINITY],
                ey: vec![],
            },
        ];
        errors_svg(&dir.0.join("e1.svg"), "flat", &flat).unwrap();
        assert!(read(&dir.0.join("e1.svg")).contains("time (s)"));
    }

    #[test]
    fn a_fleet_is_drawn_without_a_legend_and_its_errors_as_median_and_worst() {
        let dir = TempDir::new("fleet");
        let n = MAX_NAMED + 2;
        let tracks: Vec<Track> = (0..n)
            .map(|i| Track {
                id: format!("v{i}"),
                points: (0..5000)
                    .map(|k| (k as f64, i as f64 * 10.0))
                    .collect::<Vec<_>>()
                    .into(),
                desired: vec![(0.0, 0.0), (1.0, 1.0)],
            })
            .collect();
        let traj = dir.0.join("t.svg");
        trajectory_svg(&traj, "fleet", &tracks).unwrap();
        let svg = std::fs::read_to_string(&traj).unwrap();
        // Each track named once, at its start; no "desired" legend entries.
        for i in 0..n {
            assert_eq!(svg.matches(&format!(">\nv{i}\n<")).count(), 1, "v{i}");
        }
        assert!(!svg.contains("desired"));
        // Thinned: far fewer points than 5000 a track.
        assert!(svg.len() < 5000 * n * 8, "{} bytes", svg.len());
        let series: Vec<ErrorSeries> = (0..n)
            .map(|i| ErrorSeries {
                id: format!("v{i}"),
                t: vec![0.0, 1.0, 2.0],
                ex: vec![i as f64, 0.0, -(i as f64)],
                ey: vec![0.0; 3],
            })
            .collect();
        let fleet = fleet_summary(&series);
        assert_eq!(
            fleet.ex_median,
            vec![(n / 2) as f64, 0.0, -((n - 1 - n / 2) as f64)]
        );
        assert_eq!(fleet.ex_worst, vec![(n - 1) as f64, 0.0, -((n - 1) as f64)]);
        assert_eq!((fleet.ey_median[1], fleet.followers), (0.0, n));
        let err = dir.0.join("e.svg");
        errors_svg(&err, "fleet", &series).unwrap();
        let svg = std::fs::read_to_string(&err).unwrap();
        assert!(svg.contains(&format!("median of {n}")) && svg.contains(&format!("worst of {n}")));
        assert!(!svg.contains(">\nv0\n<"));
    }

    #[test]
    fn missing_directory_is_an_error_naming_the_path() {
        let dir = TempDir::new("missing");
        let path = dir.0.join("no-such-dir").join("trajectory.svg");
        let err = trajectory_svg(&path, "x", &tracks()).unwrap_err();
        assert!(format!("{err:#}").contains("no-such-dir"), "{err:#}");
        let err = errors_svg(&path, "x", &errors()).unwrap_err();
        assert!(format!("{err:#}").contains("no-such-dir"), "{err:#}");
    }

    #[test]
    fn equal_scale_on_both_axes() {
        let ((x0, x1), (y0, y1)) = equalise((0.0, 100.0), (0.0, 10.0), 600.0, 500.0);
        let (sx, sy) = ((x1 - x0) / 600.0, (y1 - y0) / 500.0);
        assert!((sx - sy).abs() < 1e-12);
        assert!(
            (0.5 * (y0 + y1) - 5.0).abs() < 1e-12,
            "padded around the centre"
        );
        assert_eq!(axis_range(Some((3.0, 3.0))), (2.0 - 0.1, 4.0 + 0.1));
    }

    #[test]
    fn tick_labels_hide_negative_zero() {
        assert_eq!(tick_label(-1.1e-16, 2.2), tick_label(0.0, 2.2));
        assert!(!tick_label(-1.1e-16, 2.2).starts_with('-'));
        assert!(tick_label(-0.25, 1.0).starts_with("-0.25"));
    }
}
