//! The `out/` writer: a Sink that writes `out/segmentation/<stem>.png` and `out/planes/<stem>.json`.
