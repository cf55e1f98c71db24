//! The browser UI, embedded in the binary at build time.
#[derive(rust_embed::RustEmbed)]
#[folder = "ui/"]
pub struct Ui;

/// The content type of a UI file by its extension.
pub fn content_type(name: &str) -> &'static str {
    match name.rsplit('.').next() {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        _ => "application/octet-stream",
    }
}
