//! `bench --plot FILE.png`: speed against error (left) and time against N (right), drawn
//! with plotters. Text uses a TrueType font from the system (DejaVu Sans or Liberation
//! Sans: Debian's `fonts-dejavu-core`).

use std::collections::BTreeMap;
use std::path::Path;

use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::bench::Row;

const FONTS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation2/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

fn load_font() -> Result<(), String> {
    for p in FONTS {
        if let Ok(bytes) = std::fs::read(p) {
            // plotters keeps fonts for the life of the process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            return register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| format!("{p} is not a usable TrueType font"));
        }
    }
    Err(format!(
        "no TrueType font for the plot's text: install fonts-dejavu-core (Debian) so that one \
         of {} exists",
        FONTS.join(", ")
    ))
}

fn err<E: std::fmt::Display>(e: E) -> String {
    format!("drawing the plot: {e}")
}

/// log10 range covering `v` (positive values), padded.
fn log_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite() && *x > 0.0)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (0.1, 10.0);
    }
    (lo / 2.0, hi * 2.0)
}

/// Draws `rows` into the PNG `path`.
pub fn draw(path: &Path, rows: &[Row]) -> Result<(), String> {
    if path.extension().is_none_or(|e| e != "png") {
        return Err(format!(
            "{}: the plot is a PNG file (FILE.png)",
            path.display()
        ));
    }
    load_font()?;
    let root = BitMapBackend::new(path, (900, 380)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (left, right) = root.split_horizontally(450);
    let series: BTreeMap<String, Vec<&Row>> = rows.iter().fold(BTreeMap::new(), |mut m, r| {
        m.entry(format!("{} {} {}", r.backend, r.pipeline, r.precision))
            .or_insert_with(Vec::new)
            .push(r);
        m
    });
    let colour = |k: usize| Palette99::pick(k).to_rgba();

    // Speed against error (the f64 rows have error 0: drawn at the axis floor).
    let floor = 1e-9;
    let (elo, ehi) = log_range(rows.iter().map(|r| r.error.max(floor)));
    let (slo, shi) = log_range(rows.iter().map(|r| r.interactions_per_s));
    // Room below the points for the legend.
    let slo = slo / 30.0;
    let mut c = ChartBuilder::on(&left)
        .caption("speed against error vs float64", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((elo..ehi).log_scale(), (slo..shi).log_scale())
        .map_err(err)?;
    c.configure_mesh()
        .light_line_style(WHITE)
        .x_desc("error against float64 (f64 rows at 1e-9)")
        .y_desc("interactions / s")
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(err)?;
    for (k, (name, rs)) in series.iter().enumerate() {
        let col = colour(k);
        c.draw_series(
            rs.iter()
                .map(|r| Circle::new((r.error.max(floor), r.interactions_per_s), 5, col.filled())),
        )
        .map_err(err)?
        .label(name.clone())
        .legend(move |(x, y)| Circle::new((x, y), 4, col.filled()));
    }
    c.configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 11))
        .draw()
        .map_err(err)?;

    // Time against N.
    let (nlo, nhi) = log_range(rows.iter().map(|r| r.n as f64));
    let (tlo, thi) = log_range(
        rows.iter()
            .flat_map(|r| [Some(r.wall_s), r.modelled_board_s])
            .flatten(),
    );
    let mut c = ChartBuilder::on(&right)
        .caption(
            "time against N (dashed: modelled board)",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((nlo..nhi).log_scale(), (tlo..thi).log_scale())
        .map_err(err)?;
    c.configure_mesh()
        .light_line_style(WHITE)
        .x_desc("N (i = j)")
        .y_desc("seconds")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(err)?;
    for (k, (_, rs)) in series.iter().enumerate() {
        let col = colour(k);
        let mut pts: Vec<(f64, f64)> = rs.iter().map(|r| (r.n as f64, r.wall_s)).collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        c.draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
            .map_err(err)?;
        c.draw_series(pts.iter().map(|&p| Circle::new(p, 3, col.filled())))
            .map_err(err)?;
        let mut model: Vec<(f64, f64)> = rs
            .iter()
            .filter_map(|r| r.modelled_board_s.map(|m| (r.n as f64, m)))
            .collect();
        model.sort_by(|a, b| a.0.total_cmp(&b.0));
        if !model.is_empty() {
            c.draw_series(DashedLineSeries::new(model, 6, 4, col.stroke_width(1)))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}
