//! Polygon rasterisation with the pixel-centre rule.
