//! `workcell batch --report`: one self-contained HTML file (no script, no network, no fonts to fetch):
//! the summary, histograms of the hand position and rotation errors and the per-stage times as inline
//! SVG, the confusion matrix, and overlay thumbnails (PNG data URIs) of every failure and of the worst
//! position errors.

pub use super::batch::Thumb;
use super::batch::{Line, Spread, Summary};
use std::fmt::Write;

/// Which lines get a thumbnail: every failure, then the `worst` largest position errors.
pub fn thumbnail_lines(lines: &[Line], worst: usize) -> Vec<&Line> {
    let mut out: Vec<&Line> = lines.iter().filter(|l| !l.pass).collect();
    let mut by_error: Vec<&Line> = lines
        .iter()
        .filter(|l| l.pass && l.position_error_mm.is_some())
        .collect();
    by_error.sort_by(|a, b| {
        b.position_error_mm
            .unwrap_or(0.0)
            .total_cmp(&a.position_error_mm.unwrap_or(0.0))
            .then(a.image.cmp(&b.image))
    });
    out.extend(by_error.into_iter().take(worst));
    out
}

pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub fn base64(b: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(b.len().div_ceil(3) * 4);
    for c in b.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        for i in 0..4 {
            if i <= c.len() {
                s.push(A[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// The bar fill of every plot (tests look for it in a screenshot).
pub const BAR_FILL: &str = "#1f5fa8";

/// A histogram of `values` as an SVG (20 bins from 0 to the largest value).
fn histogram(title: &str, unit: &str, values: &[f64]) -> String {
    let (w, h, pad) = (480.0, 200.0, 30.0);
    let mut s = format!(
        "<figure><figcaption>{}</figcaption><svg class=\"plot\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\">",
        esc(title)
    );
    let max = values.iter().copied().fold(0.0, f64::max);
    if values.is_empty() || max <= 0.0 {
        let _ = write!(
            s,
            "<text x=\"{pad}\" y=\"{}\">no values</text></svg></figure>",
            h / 2.0
        );
        return s;
    }
    let bins = 20usize;
    let mut counts = vec![0usize; bins];
    for v in values {
        let k = ((v / max) * bins as f64).floor() as usize;
        counts[k.min(bins - 1)] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64;
    let bw = (w - 2.0 * pad) / bins as f64;
    for (k, c) in counts.iter().enumerate() {
        let bh = (h - 2.0 * pad) * (*c as f64 / top);
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{BAR_FILL}\"><title>{c}</title></rect>",
            pad + k as f64 * bw + 1.0,
            h - pad - bh,
            bw - 2.0,
            bh
        );
    }
    let _ = write!(
        s,
        "<line x1=\"{pad}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"#000\"/>\
         <text x=\"{pad}\" y=\"{2}\" font-size=\"11\">0</text>\
         <text x=\"{1}\" y=\"{2}\" font-size=\"11\" text-anchor=\"end\">{3:.4} {4}</text>\
         <text x=\"{pad}\" y=\"{5}\" font-size=\"11\">{6} (max bin)</text></svg></figure>",
        h - pad,
        w - pad,
        h - pad + 14.0,
        max,
        esc(unit),
        pad - 8.0,
        top
    );
    s
}

/// Per-stage median (bar) and p95 (tick) times as an SVG.
fn stages(time: &std::collections::BTreeMap<String, Spread>) -> String {
    let rows: Vec<(&String, &Spread)> = time.iter().collect();
    let (w, row, pad) = (480.0, 24.0, 90.0);
    let h = row * rows.len() as f64 + 30.0;
    let max = rows
        .iter()
        .filter_map(|(_, s)| s.p95)
        .fold(0.0, f64::max)
        .max(1e-9);
    let mut s = format!(
        "<figure><figcaption>Time per stage (ms): median bar, p95 tick</figcaption><svg class=\"plot\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\">"
    );
    for (i, (name, sp)) in rows.iter().enumerate() {
        let y = 10.0 + i as f64 * row;
        let scale = (w - pad - 100.0) / max;
        let med = sp.median.unwrap_or(0.0);
        let _ = write!(
            s,
            "<text x=\"0\" y=\"{:.1}\" font-size=\"12\">{}</text><rect x=\"{pad}\" y=\"{y:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{BAR_FILL}\"/>",
            y + row * 0.6,
            esc(name),
            (med * scale).max(1.0),
            row * 0.7
        );
        if let Some(p) = sp.p95 {
            let x = pad + p * scale;
            let _ = write!(
                s,
                "<line x1=\"{x:.1}\" y1=\"{y:.1}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#000\" stroke-width=\"2\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{med:.2} / {p:.2}</text>",
                y + row * 0.7,
                x + 4.0,
                y + row * 0.6
            );
        }
    }
    s.push_str("</svg></figure>");
    s
}

fn spread_row(name: &str, s: &Spread) -> String {
    let f = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_else(|| "–".into());
    format!(
        "<tr><th>{}</th><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
        esc(name),
        s.n,
        f(s.median),
        f(s.p95),
        f(s.max)
    )
}

/// The report's HTML: its head, then one section after another.
pub fn report_html(title: &str, lines: &[Line], summary: &Summary, thumbs: &[Thumb]) -> String {
    let mut h = head(title);
    h.push_str(&status_section(summary));
    h.push_str(&error_section(lines, summary));
    h.push_str(&recognition_section(summary));
    h.push_str(&failure_section(lines, summary));
    h.push_str(&thumb_section(thumbs));
    h.push_str("</body></html>\n");
    h
}

/// The document's head (title, style) and its heading.
fn head(title: &str) -> String {
    format!(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title><style>\
         body{{font-family:sans-serif;margin:24px;color:#111}}table{{border-collapse:collapse;margin:8px 0}}\
         td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}th{{background:#eee}}\
         .fail{{color:#b00}}figure{{display:inline-block;margin:8px 16px 8px 0}}figcaption{{font-weight:bold}}\
         .thumbs figure{{width:330px}}.thumbs img{{width:320px;border:1px solid #888}}</style></head><body>\
         <h1>{t}</h1>",
        t = esc(title)
    )
}

/// Passed and failed, and the images per status.
fn status_section(summary: &Summary) -> String {
    let mut h = format!(
        "<p>{} images, <b>{}</b> passed, <b class=\"{}\">{}</b> failed.</p><table><tr><th>status</th><th>images</th></tr>",
        summary.images,
        summary.passed,
        if summary.failed > 0 { "fail" } else { "" },
        summary.failed
    );
    for (k, v) in &summary.by_status {
        let _ = write!(h, "<tr><th>{}</th><td>{v}</td></tr>", esc(k));
    }
    h.push_str("</table>");
    h
}

/// The errors against the truth (table and histograms) and the per-stage times.
fn error_section(lines: &[Line], summary: &Summary) -> String {
    let mut h = String::from("<h2>Errors against the truth</h2><table><tr><th></th><th>n</th><th>median</th><th>p95</th><th>max</th></tr>");
    h.push_str(&spread_row("hand position (mm)", &summary.position_error_mm));
    h.push_str(&spread_row("hand rotation (°)", &summary.rotation_error_deg));
    h.push_str(&spread_row("joint targets (°)", &summary.joint_error_deg));
    h.push_str("</table>");
    let pos: Vec<f64> = lines.iter().filter_map(|l| l.position_error_mm).collect();
    let rot: Vec<f64> = lines.iter().filter_map(|l| l.rotation_error_deg).collect();
    h.push_str(&histogram("Hand position error", "mm", &pos));
    h.push_str(&histogram("Hand rotation error", "°", &rot));
    if let Some(t) = &summary.time_ms {
        h.push_str(&stages(t));
    }
    h
}

/// The recognition accuracy and the confusion matrix.
fn recognition_section(summary: &Summary) -> String {
    let mut h = format!(
        "<h2>Recognition</h2><p>accuracy {}</p>",
        summary
            .recognition_accuracy
            .map(|a| format!("{:.2} %", a * 100.0))
            .unwrap_or_else(|| "– (no truth)".into())
    );
    let found: std::collections::BTreeSet<&String> =
        summary.confusion.values().flat_map(|m| m.keys()).collect();
    h.push_str("<table><tr><th>true ↓ / recognised →</th>");
    for f in &found {
        let _ = write!(h, "<th>{}</th>", esc(f));
    }
    h.push_str("</tr>");
    for (t, row) in &summary.confusion {
        let _ = write!(h, "<tr><th>{}</th>", esc(t));
        for f in &found {
            let n = row.get(*f).copied().unwrap_or(0);
            let cls = if *f != t && n > 0 { " class=\"fail\"" } else { "" };
            let _ = write!(h, "<td{cls}>{n}</td>");
        }
        h.push_str("</tr>");
    }
    h.push_str("</table>");
    h
}

/// The images that did not pass and why (nothing when every image passed).
fn failure_section(lines: &[Line], summary: &Summary) -> String {
    let mut h = String::new();
    if summary.failures.is_empty() {
        return h;
    }
    h.push_str("<h2>Failures</h2><table><tr><th>image</th><th>status</th><th>why</th></tr>");
    for l in lines.iter().filter(|l| !l.pass) {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td class=\"fail\">{}</td></tr>",
            esc(&l.image),
            esc(&l.status),
            esc(&l.failures.join("; "))
        );
    }
    h.push_str("</table>");
    h
}

/// The overlay thumbnails as PNG data URIs (nothing without thumbnails).
fn thumb_section(thumbs: &[Thumb]) -> String {
    let mut h = String::new();
    if thumbs.is_empty() {
        return h;
    }
    h.push_str("<h2>Failures and largest errors</h2><div class=\"thumbs\">");
    for t in thumbs {
        let _ = write!(
            h,
            "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}</figcaption><div>{2}</div></figure>",
            esc(&t.image),
            base64(&t.png),
            esc(&t.caption)
        );
    }
    h.push_str("</div>");
    h
}
