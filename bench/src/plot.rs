//! PNG plots, drawn with plotters' bitmap backend and a bundled font (DejaVu Sans, in
//! `bench/assets/`), so no system font or package is needed.

use std::path::Path;
use std::sync::Once;

use anyhow::anyhow;
use hdrhistogram::Histogram;
use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plotting failed: {e:?}")
}

/// The series' labels in a box at the upper left, on translucent white so curves behind show.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    font_size: u32,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", font_size))
        .draw()
        .map_err(err)
}

/// The classic HdrHistogram percentile plot: latency (us, log) against percentile on the
/// `1 / (1 - q)` scale (0 %, 90 %, 99 %, 99.9 %, 99.99 %), one curve per histogram.
pub fn percentile_plot(
    path: &Path,
    title: &str,
    curves: &[(&str, &Histogram<u64>)],
) -> anyhow::Result<()> {
    register_font();
    let curves: Vec<_> = curves.iter().filter(|(_, h)| !h.is_empty()).collect();
    let max_x = curves
        .iter()
        .map(|(_, h)| (h.len() as f64).log10().clamp(1.0, 5.0))
        .fold(1.0, f64::max);
    let (mut lo, mut hi) = (f64::MAX, 0.0f64);
    for (_, h) in &curves {
        lo = lo.min(h.min() as f64 / 1000.0);
        hi = hi.max(h.max() as f64 / 1000.0);
    }
    if curves.is_empty() {
        (lo, hi) = (0.1, 1.0);
    }
    let lo = (lo * 0.8).max(0.01);
    let hi = (hi * 1.5).max(lo * 10.0);
    let root = BitMapBackend::new(path, (1100, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..max_x, (lo..hi).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency, us (log)")
        .x_labels(max_x as usize + 1)
        .x_label_formatter(&|x| {
            let q = 100.0 * (1.0 - 10f64.powf(-x));
            if *x < 0.5 {
                "0%".to_owned()
            } else {
                format!("{q:.*}%", (x.round() as usize).saturating_sub(2))
            }
        })
        .y_label_formatter(&|y| format!("{y}"))
        .draw()
        .map_err(err)?;
    for (i, (label, h)) in curves.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let steps = 400;
        let points: Vec<(f64, f64)> = (0..=steps)
            .map(|j| {
                let x = max_x * j as f64 / steps as f64;
                let q = (1.0 - 10f64.powf(-x)).min(1.0);
                (x, (h.value_at_quantile(q) as f64 / 1000.0).max(lo))
            })
            .collect();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(err)?
            .label(format!("{label} (n={})", h.len()))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    draw_legend(&mut chart, 15)?;
    root.present().map_err(err)?;
    Ok(())
}

/// Tick lateness (us, log) against time (s) for each series, with the period drawn in.
pub fn lateness_over_time(
    path: &Path,
    period_ns: u64,
    series: &[(&str, &Vec<u64>)],
) -> anyhow::Result<()> {
    register_font();
    let dt = period_ns as f64 / 1e9;
    let max_t = series
        .iter()
        .map(|(_, s)| s.len() as f64 * dt)
        .fold(dt, f64::max);
    let hi = series
        .iter()
        .flat_map(|(_, s)| s.iter().copied())
        .max()
        .unwrap_or(1000) as f64
        / 1000.0;
    let hi = (hi * 1.5).max(period_ns as f64 / 1000.0 * 2.0);
    let lo = 0.1;
    let root =
        BitMapBackend::new(path, (1100, 300 * series.len().max(1) as u32 + 50)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (top, body) = root.split_vertically(40);
    top.titled(
        "Tick lateness against the absolute schedule (dashed: one period)",
        ("sans-serif", 22),
    )
    .map_err(err)?;
    let panels = body.split_evenly((series.len().max(1), 1));
    for (i, ((label, s), panel)) in series.iter().zip(panels.iter()).enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let mut chart = ChartBuilder::on(panel)
            .caption(*label, ("sans-serif", 17))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..max_t, (lo..hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time, s")
            .y_desc("lateness, us")
            .y_label_formatter(&|y| format!("{y}"))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                s.iter()
                    .enumerate()
                    .map(|(k, v)| (k as f64 * dt, (*v as f64 / 1000.0).max(lo))),
                color,
            ))
            .map_err(err)?;
        let p = period_ns as f64 / 1000.0;
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, p), (max_t, p)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// One panel of a stacked time plot.
#[derive(Debug)]
pub struct Panel<'a> {
    pub label: &'a str,
    pub values: Vec<f64>,
}

/// Stacked panels sharing the time axis (the swing-up's x, theta1, theta2, u and stage).
pub fn stacked_time_plot(
    path: &Path,
    title: &str,
    t: &[f64],
    panels: &[Panel<'_>],
) -> anyhow::Result<()> {
    register_font();
    let root =
        BitMapBackend::new(path, (1100, 220 * panels.len().max(1) as u32 + 50)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (top, body) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 22)).map_err(err)?;
    let areas = body.split_evenly((panels.len().max(1), 1));
    let t_max = t.last().copied().unwrap_or(1.0).max(1e-3);
    for (i, (panel, area)) in panels.iter().zip(areas.iter()).enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let (mut lo, mut hi) = panel
            .values
            .iter()
            .filter(|v| v.is_finite())
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        if lo > hi {
            (lo, hi) = (-1.0, 1.0);
        }
        let pad = ((hi - lo) * 0.08).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(if i + 1 == panels.len() { 35 } else { 20 })
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..t_max, (lo - pad)..(hi + pad))
            .map_err(err)?;
        chart
            .configure_mesh()
            .y_desc(panel.label)
            .x_desc(if i + 1 == panels.len() { "time, s" } else { "" })
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                t.iter().copied().zip(panel.values.iter().copied()),
                color.stroke_width(2),
            ))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// One curve of an [`xy_plot`].
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Index into the palette (curves of one thing share it).
    pub color: usize,
    pub dashed: bool,
}

/// Curves on log-log axes with a legend (figures against frame size, against loops).
pub fn xy_plot(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> anyhow::Result<()> {
    register_font();
    let all = || series.iter().flat_map(|s| s.points.iter().copied());
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::MAX, 0.0f64, f64::MAX, 0.0f64);
    for (x, y) in all().filter(|(x, y)| positive(*x) && positive(*y)) {
        (x_lo, x_hi) = (x_lo.min(x), x_hi.max(x));
        (y_lo, y_hi) = (y_lo.min(y), y_hi.max(y));
    }
    if x_lo > x_hi {
        (x_lo, x_hi, y_lo, y_hi) = (1.0, 10.0, 1.0, 10.0);
    }
    let (x_lo, x_hi) = (x_lo / 1.3, (x_hi * 1.3).max(x_lo * 2.0));
    let (y_lo, y_hi) = (y_lo / 1.5, (y_hi * 1.5).max(y_lo * 2.0));
    let root = BitMapBackend::new(path, (1100, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d((x_lo..x_hi).log_scale(), (y_lo..y_hi).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y}"))
        .draw()
        .map_err(err)?;
    for s in series {
        let color = PALETTE[s.color % PALETTE.len()];
        let points: Vec<_> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| positive(*x) && positive(*y))
            .collect();
        let style = color.stroke_width(2);
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))
        } else {
            chart.draw_series(LineSeries::new(points.clone(), style))
        }
        .map_err(err)?;
        let dashed = s.dashed;
        drawn.label(&s.label).legend(move |(x, y)| {
            let line = vec![(x, y), (x + if dashed { 8 } else { 20 }, y)];
            PathElement::new(line, color.stroke_width(2))
        });
        chart
            .draw_series(points.iter().map(|p| Circle::new(*p, 3, color.filled())))
            .map_err(err)?;
    }
    draw_legend(&mut chart, 14)?;
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_written_as_png() {
        let dir = std::env::temp_dir().join(format!("bench-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut h = crate::stats::histogram();
        for v in 1..=10_000u64 {
            h.record(v * 100).unwrap();
        }
        let p = dir.join("p.png");
        percentile_plot(&p, "test", &[("a", &h)]).unwrap();
        let l = dir.join("l.png");
        let s: Vec<u64> = (0..1000).map(|k| 50_000 + k * 10).collect();
        lateness_over_time(&l, 1_000_000, &[("a", &s)]).unwrap();
        let t = dir.join("t.png");
        let time: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
        stacked_time_plot(
            &t,
            "t",
            &time,
            &[Panel {
                label: "x",
                values: time.iter().map(|v| v.sin()).collect(),
            }],
        )
        .unwrap();
        let x = dir.join("x.png");
        xy_plot(
            &x,
            "x",
            "a",
            "b",
            &[Series {
                label: "s".into(),
                points: vec![(1.0, 2.0), (10.0, 30.0)],
                color: 0,
                dashed: true,
            }],
        )
        .unwrap();
        for f in [&p, &l, &t, &x] {
            let bytes = std::fs::read(f).unwrap();
            assert_eq!(&bytes[1..4], b"PNG");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
