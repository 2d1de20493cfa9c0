//! Small helpers the scenes share: CSV files and line plots (plotters, PNG).

use std::io::Write;
use std::path::Path;

use plotters::prelude::*;

/// One line of a plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Draw points instead of a line.
    pub markers: bool,
}

impl Series {
    /// A line.
    pub fn line(label: &str, points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.to_string(),
            points,
            markers: false,
        }
    }

    /// Markers.
    pub fn points(label: &str, points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.to_string(),
            points,
            markers: true,
        }
    }
}

/// Axes of a plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Axes<'a> {
    /// Title over the plot.
    pub title: &'a str,
    /// x label.
    pub x: &'a str,
    /// y label.
    pub y: &'a str,
    /// Logarithmic y axis (non-positive values are left out).
    pub log_y: bool,
}

fn colour(k: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(140, 86, 75),
        RGBColor(23, 190, 207),
        RGBColor(0, 0, 0),
    ];
    C[k % C.len()]
}

/// Draws `series` into a PNG of 900 x 560 pixels.
pub fn plot(path: &Path, axes: &Axes, series: &[Series]) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("plot {}: {e}", path.display());
    let keep = |y: f64| y.is_finite() && (!axes.log_y || y > 0.0);
    let pts = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| keep(p.1));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return Err(err(&"no finite points to draw"));
    }
    if x1 == x0 {
        x1 = x0 + 1.0;
    }
    if y1 == y0 {
        y1 = y0 + y0.abs().max(1e-300);
    }
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(axes.x)
                .y_desc(axes.y)
                .x_label_formatter(&|v| format!("{v:.3}"))
                .y_label_formatter(&|v| {
                    if axes.log_y || v.abs() < 1e-3 || v.abs() >= 1e4 {
                        format!("{v:.1e}")
                    } else {
                        format!("{v:.3}")
                    }
                })
                .draw()
                .map_err(|e| err(&e))?;
            for (k, s) in series.iter().enumerate() {
                let c = colour(k);
                let data: Vec<(f64, f64)> =
                    s.points.iter().copied().filter(|p| keep(p.1)).collect();
                if s.markers {
                    chart
                        .draw_series(data.iter().map(|&p| Circle::new(p, 3, c.filled())))
                        .map_err(|e| err(&e))?
                        .label(s.label.as_str())
                        .legend(move |(x, y)| Circle::new((x + 10, y), 3, c.filled()));
                } else {
                    chart
                        .draw_series(LineSeries::new(data, c.stroke_width(2)))
                        .map_err(|e| err(&e))?
                        .label(s.label.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(&e))?;
        }};
    }
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(axes.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(90);
    if axes.log_y {
        draw!(
            builder
                .build_cartesian_2d(x0..x1, (y0 * 0.8..y1 * 1.25).log_scale())
                .map_err(|e| err(&e))?
        );
    } else {
        let pad = 0.05 * (y1 - y0);
        draw!(
            builder
                .build_cartesian_2d(x0..x1, y0 - pad..y1 + pad)
                .map_err(|e| err(&e))?
        );
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Writes a CSV file: a header line and rows.
pub fn csv(path: &Path, header: &[&str], rows: &[Vec<f64>]) -> Result<(), String> {
    let err = |e: std::io::Error| format!("{}: {e}", path.display());
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(err)?);
    writeln!(f, "{}", header.join(",")).map_err(err)?;
    for r in rows {
        let line: Vec<String> = r.iter().map(|v| format!("{v:e}")).collect();
        writeln!(f, "{}", line.join(",")).map_err(err)?;
    }
    f.flush().map_err(err)
}
