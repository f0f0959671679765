//! Line charts as PNG (plotters, with an embedded DejaVu Sans so no system font is needed).

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use tempo_core::{BoxError, Error, Result, ResultExt, write_atomic_with};

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // The bytes are a valid TrueType font shipped in the repository (assets/, with its licence).
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        );
    });
}

/// One line of a chart.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points, in x order.
    pub points: Vec<(f64, f64)>,
    /// Dashed (drawn with markers only) instead of solid.
    pub dashed: bool,
}

/// Draws `series` into a PNG at `path` (written to a temp file first, then renamed).
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    y_range: (f64, f64),
    series: &[Series],
) -> Result<()> {
    register_font();
    let (x0, x1) = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    if !x0.is_finite() {
        return Err(Error::refused(format!("nothing to plot for {title}")));
    }
    // Points at one x only (one task and setting, say) still plot, on an axis around them.
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { (x0 - 0.5, x1 + 0.5) };
    write_atomic_with(path, |tmp: &Path| -> Result<(), BoxError> {
        let root = BitMapBackend::new(tmp, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y_range.0..y_range.1)?;
        chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style(("sans-serif", 15)).draw()?;
        for (i, s) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let style = ShapeStyle { color, filled: false, stroke_width: if s.dashed { 1 } else { 3 } };
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), style))?
                .label(s.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 4, color.filled())))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
        root.present()?;
        Ok(())
    })
    .context_with(|| format!("cannot render the chart {}", path.display()))
}

/// A labelled point of a [`frontier_chart`], with its 95% intervals on either axis where known.
pub struct Marker {
    /// Label drawn beside the point (and, for adaptive points, in the legend).
    pub label: String,
    /// Cost.
    pub x: f64,
    /// SR (%).
    pub y: f64,
    /// Interval of `x`, drawn as a horizontal error bar.
    pub x_ci: Option<[f64; 2]>,
    /// Interval of `y`, drawn as a vertical error bar.
    pub y_ci: Option<[f64; 2]>,
}

/// SR against cost: the fixed-k envelope as a line through `envelope` (its kept `(cost, SR)`
/// points in cost order), every fixed point as a grey dot labelled with its `label` (k), and every
/// adaptive point as a coloured marker with its label, its error bars and a legend entry.
pub fn frontier_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    envelope: &[(f64, f64)],
    fixed: &[Marker],
    adaptive: &[Marker],
) -> Result<()> {
    register_font();
    let all = || fixed.iter().chain(adaptive);
    let xs = all().flat_map(|m| [m.x, m.x_ci.map_or(m.x, |c| c[0]), m.x_ci.map_or(m.x, |c| c[1])]);
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    if !x0.is_finite() {
        return Err(Error::refused(format!("nothing to plot for {title}")));
    }
    let ys = all().flat_map(|m| [m.y, m.y_ci.map_or(m.y, |c| c[0]), m.y_ci.map_or(m.y, |c| c[1])]);
    let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
    let pad = ((x1 - x0) * 0.08).max(0.5);
    let (x0, x1) = ((x0 - pad).max(0.0), x1 + pad);
    let (y0, y1) = ((y0 - 5.0).max(0.0), (y1 + 5.0).min(105.0).max(y0 + 1.0));
    write_atomic_with(path, |tmp: &Path| -> Result<(), BoxError> {
        let root = BitMapBackend::new(tmp, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("success rate (%)")
            .label_style(("sans-serif", 15))
            .draw()?;
        let grey = RGBColor(90, 90, 90);
        chart
            .draw_series(LineSeries::new(envelope.iter().copied(), grey.stroke_width(2)))?
            .label("fixed-k frontier")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2)));
        for m in fixed {
            chart.draw_series(std::iter::once(
                EmptyElement::at((m.x, m.y))
                    + Circle::new((0, 0), 4, grey.filled())
                    + Text::new(m.label.clone(), (6, 4), ("sans-serif", 14).into_font().color(&grey)),
            ))?;
        }
        for (i, m) in adaptive.iter().enumerate() {
            // Dark, distinct colours (Palette99's third is a yellow that does not read on white).
            const COLORS: [RGBColor; 6] = [
                RGBColor(30, 90, 200),
                RGBColor(210, 30, 30),
                RGBColor(30, 150, 60),
                RGBColor(150, 60, 180),
                RGBColor(220, 110, 0),
                RGBColor(0, 150, 160),
            ];
            let color = COLORS[i % COLORS.len()].to_rgba();
            let bar = ShapeStyle { color, filled: false, stroke_width: 1 };
            // Error bars (plotters' `ErrorBar` is behind a feature this build leaves off): a line
            // and a cap at each end.
            let vertical = m.y_ci.map(|[lo, hi]| ((m.x, lo), (m.x, hi), [(-4, 0), (4, 0)]));
            let horizontal = m.x_ci.map(|[lo, hi]| ((lo, m.y), (hi, m.y), [(0, -4), (0, 4)]));
            for (a, b, cap) in [vertical, horizontal].into_iter().flatten() {
                chart.draw_series(std::iter::once(PathElement::new(vec![a, b], bar)))?;
                for end in [a, b] {
                    chart.draw_series(std::iter::once(
                        EmptyElement::at(end) + PathElement::new(cap.to_vec(), bar),
                    ))?;
                }
            }
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((m.x, m.y))
                        + TriangleMarker::new((0, 0), 7, color.filled())
                        + Text::new(m.label.clone(), (8, -18), ("sans-serif", 14).into_font().color(&color)),
                ))?
                .label(m.label.clone())
                .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 6, color.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
        root.present()?;
        Ok(())
    })
    .context_with(|| format!("cannot render the chart {}", path.display()))
}

/// One episode's calibrated ratio `r_t` against the continue threshold, with replans marked and the
/// hard stages shaded (the paper's trace figure). `points` are `(u, r_t)`, `replans` the steps where
/// the remainder was discarded, `hard` the `[start, end)` step spans of hard stages.
pub fn trace_chart(
    path: &Path,
    title: &str,
    points: &[(f64, f64)],
    replans: &[f64],
    hard: &[(f64, f64)],
    threshold: f64,
) -> Result<()> {
    register_font();
    if points.is_empty() {
        return Err(Error::refused(format!("nothing to plot for {title}")));
    }
    let x1 = points.iter().map(|p| p.0).fold(1.0f64, f64::max) + 1.0;
    let finite: Vec<f64> = points.iter().map(|p| p.1).filter(|v| v.is_finite()).collect();
    let (lo, hi) = finite.iter().fold((0.0f64, 2.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    let (y0, y1) = (lo.max(-3.0) - 0.1, hi.min(6.0) + 0.1);
    write_atomic_with(path, |tmp: &Path| -> Result<(), BoxError> {
        let root = BitMapBackend::new(tmp, (900, 420)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("step u")
            .y_desc("calibrated ratio r_t")
            .label_style(("sans-serif", 14))
            .draw()?;
        let shade = RGBColor(255, 200, 150).mix(0.5);
        chart
            .draw_series(hard.iter().map(|&(a, b)| Rectangle::new([(a, y0), (b, y1)], shade.filled())))?
            .label("hard stage")
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], shade.filled()));
        chart
            .draw_series(LineSeries::new([(0.0, threshold), (x1, threshold)], BLACK.stroke_width(1)))?
            .label("threshold")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        let blue = RGBColor(30, 90, 200);
        let clipped: Vec<(f64, f64)> = points.iter().map(|&(u, r)| (u, r.clamp(y0, y1))).collect();
        chart
            .draw_series(LineSeries::new(clipped.iter().copied(), blue.stroke_width(2)))?
            .label("r_t")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
        chart.draw_series(clipped.iter().map(|&p| Circle::new(p, 3, blue.filled())))?;
        let red = RGBColor(210, 30, 30);
        chart
            .draw_series(replans.iter().map(|&u| Cross::new((u, threshold), 6, red.stroke_width(2))))?
            .label("replan (remainder discarded)")
            .legend(move |(x, y)| Cross::new((x + 10, y), 6, red.stroke_width(2)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
        root.present()?;
        Ok(())
    })
    .context_with(|| format!("cannot render the chart {}", path.display()))
}

/// A bar per label (for example `kappa_task` per task), with a dashed reference line at `reference`.
pub fn bar_chart(
    path: &Path,
    title: &str,
    y_label: &str,
    bars: &[(String, f64)],
    reference: f64,
) -> Result<()> {
    register_font();
    if bars.is_empty() {
        return Err(Error::refused(format!("nothing to plot for {title}")));
    }
    let top = bars.iter().map(|b| b.1).fold(reference, f64::max) * 1.15;
    let n = bars.len();
    write_atomic_with(path, |tmp: &Path| -> Result<(), BoxError> {
        let root = BitMapBackend::new(tmp, (900, 480)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(60)
            .y_label_area_size(56)
            .build_cartesian_2d((0..n - 1).into_segmented(), 0.0..top)?;
        let names: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc(y_label)
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .label_style(("sans-serif", 14))
            .draw()?;
        let color = Palette99::pick(0).to_rgba();
        chart.draw_series(bars.iter().enumerate().map(|(i, b)| {
            let mut bar = Rectangle::new(
                [(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), b.1)],
                color.filled(),
            );
            bar.set_margin(0, 0, 12, 12);
            bar
        }))?;
        chart.draw_series(LineSeries::new(
            [(SegmentValue::Exact(0), reference), (SegmentValue::Last, reference)],
            ShapeStyle { color: BLACK.to_rgba(), filled: false, stroke_width: 1 },
        ))?;
        root.present()?;
        Ok(())
    })
    .context_with(|| format!("cannot render the chart {}", path.display()))
}

/// Progress traces: each series is `(label, v_t)` pairs of one episode, drawn against the diagonal
/// `v_t = label` that a perfect monitor follows.
pub fn progress_chart(path: &Path, title: &str, traces: Vec<Series>) -> Result<()> {
    let mut series = traces;
    series.push(Series {
        label: "v_t = u / T_ep".into(),
        points: vec![(0.0, 0.0), (1.0, 1.0)],
        dashed: true,
    });
    line_chart(
        path,
        title,
        "u / T_ep after the candidate slice (label)",
        "predicted progress v_t",
        (0.0, 1.02),
        &series,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chart(points: Vec<(f64, f64)>) -> Result<Vec<u8>, BoxError> {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("chart.png");
        let series = [Series { label: "a".into(), points, dashed: true }];
        line_chart(&path, "title", "x", "y", (0.0, 1.0), &series)?;
        Ok(std::fs::read(&path)?)
    }

    #[test]
    fn a_single_point_plots_and_no_point_is_an_error() {
        let png = chart(vec![(3.0, 0.5)]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let e = chart(Vec::new()).unwrap_err().to_string();
        assert!(e.contains("nothing to plot for title"), "{e}");
    }

    #[test]
    fn a_chart_that_cannot_be_written_names_its_path_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("chart.png");
        std::fs::create_dir(&path).unwrap();
        let series = [Series { label: "a".into(), points: vec![(1.0, 0.5)], dashed: false }];
        let e = line_chart(&path, "title", "x", "y", (0.0, 1.0), &series).unwrap_err();
        assert!(format!("{e:#}").contains(&path.display().to_string()), "{e:#}");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["chart.png"], "only the blocking folder is left");
    }
}
