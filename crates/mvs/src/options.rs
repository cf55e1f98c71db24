//! Every setting of the stereo, with its default. Defaults follow the published methods
//! (`spec/mvs.md`) where those fit a car driving forward; the differences are noted.

#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Largest side of the maps in pixels; images larger than this are scaled down (the maps keep
    /// the image's aspect, and the camera is scaled as COLMAP scales it). `None`: the image size.
    pub max_image_size: Option<u32>,
    /// Source views per reference image, chosen from the sparse model.
    pub sources: usize,
    /// Scales of the coarse-to-fine pyramid (1 = the map size only).
    pub scales: usize,
    /// Photometric iterations at each coarser scale (each one red and one black half-sweep).
    pub iterations: usize,
    /// Photometric iterations at the finest scale (before the planar prior's).
    pub fine_iterations: usize,
    /// Iterations of the geometric-consistency pass (0: no `.geometric.bin`).
    pub geometric_iterations: usize,
    /// Iterations with the planar prior after the photometric ones at the finest scale.
    pub planar_prior: bool,
    pub prior_iterations: usize,
    /// Window radius in pixels (11×11 for 5) and the step between its samples.
    pub window_radius: usize,
    pub window_step: usize,
    /// Bilateral weights: spatial σ in pixels, intensity σ for intensities in [0, 1].
    pub sigma_spatial: f32,
    pub sigma_color: f32,
    /// A source view takes part in a pixel's cost only where the rays meet at this angle or more.
    pub min_triangulation_angle_deg: f32,
    /// Geometric pass: cost += regularizer · min(forward-backward error, max) per view, in pixels.
    pub geom_regularizer: f32,
    pub geom_max_error_px: f32,
    /// Filtering: a view supports a pixel where its NCC is at least `filter_min_ncc`, its
    /// triangulation angle at least `filter_min_triangulation_angle_deg` and (geometric maps) its
    /// forward-backward error at most `filter_geom_max_error_px`; a pixel needs
    /// `filter_min_consistent` supporting views.
    pub filter_min_ncc: f32,
    pub filter_min_triangulation_angle_deg: f32,
    pub filter_geom_max_error_px: f32,
    pub filter_min_consistent: usize,
    /// Connected regions of kept pixels smaller than this are removed (0: none).
    pub filter_min_region_px: usize,
    /// Seed of the per-pixel random numbers.
    pub seed: u64,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            max_image_size: None,
            sources: 6,
            scales: 3,
            iterations: 3,
            fine_iterations: 2,
            geometric_iterations: 2,
            planar_prior: true,
            prior_iterations: 1,
            window_radius: 5,
            window_step: 2,
            sigma_spatial: 5.0,
            sigma_color: 0.2,
            // Forward motion gives small angles far ahead: below a degree a pixel's error is
            // more than 5 % of its depth, so such views only add noise.
            min_triangulation_angle_deg: 1.0,
            geom_regularizer: 0.3,
            geom_max_error_px: 3.0,
            filter_min_ncc: 0.3,
            filter_min_triangulation_angle_deg: 1.5,
            filter_geom_max_error_px: 1.0,
            filter_min_consistent: 2,
            filter_min_region_px: 40,
            seed: 0,
        }
    }
}

impl Options {
    /// Checks ranges that would otherwise fail deep inside the computation.
    pub fn validate(&self) -> Result<(), String> {
        if self.sources == 0 {
            return Err("sources must be at least 1".into());
        }
        if self.scales == 0 || self.scales > 6 {
            return Err(format!("scales must be 1 to 6, got {}", self.scales));
        }
        if self.window_step == 0 || self.window_radius == 0 {
            return Err("window radius and step must be at least 1".into());
        }
        if crate::ncc::Window::count(self.window_radius, self.window_step) > crate::ncc::MAX_SAMPLES {
            return Err(format!(
                "a window of radius {} sampled every {} px has more than {} samples",
                self.window_radius,
                self.window_step,
                crate::ncc::MAX_SAMPLES
            ));
        }
        if let Some(n) = self.max_image_size {
            if n < 32 {
                return Err(format!("max image size must be at least 32 px, got {n}"));
            }
        }
        let positive = [self.sigma_spatial, self.sigma_color];
        if positive.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err("sigma_spatial and sigma_color must be positive".into());
        }
        Ok(())
    }
}
