// The simulated cell's camera and mask (handeye-sim): one definition for the simulator and the
// benchmarks that time its frames.
#pragma once

#include "handeye/sim/renderer.hpp"

namespace handeye::sim {

/// 1024 x 768, f 1000 px, principal point at the centre; a modified circle grid of 7 x 9 dots at
/// a 20 mm pitch (8 mm dots, 13 mm origin dot); noise 2 grey levels, lighting 0.15, blur 0.6 px,
/// edges supersampled 8 x 8. The simulator sets a seed per frame.
inline RenderSettings cell_render_settings() {
  RenderSettings s;
  s.width_px = 1024;
  s.height_px = 768;
  s.intrinsics = {1000.0, 1000.0, 511.5, 383.5, 0.0, 0.0};
  s.mask = vision::MaskSpec{vision::MaskType::kModifiedCircleGrid, 7, 9, 0.02, 0.008, 0.013, vision::Polarity::kAuto};
  s.noise_sigma_grey = 2.0;
  s.lighting_variation = 0.15;
  s.blur_sigma_px = 0.6;
  s.supersampling = 8;
  return s;
}

}  // namespace handeye::sim
