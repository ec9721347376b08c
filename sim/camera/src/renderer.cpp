#include "handeye/sim/renderer.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>

#include "handeye/core/rotation.hpp"
#include "handeye/io/pose_json.hpp"

namespace handeye::sim {

namespace {
/// Runs body over row ranges on OpenCV's thread pool; serially where the pool's synchronisation
/// is invisible (a ThreadSanitizer build, HANDEYE_RENDER_SERIAL).
template <typename Body>
void for_rows(const cv::Range& rows, const Body& body) {
#ifdef HANDEYE_RENDER_SERIAL
  body(rows);
#else
  cv::parallel_for_(rows, body);
#endif
}
}  // namespace

void RenderSettings::validate() const {
  auto fail = [](const char* field, double v, const char* rule) {
    std::ostringstream os;
    os << "render." << field << " = " << v << ": " << rule;
    throw std::invalid_argument(os.str());
  };
  if (width_px < 16 || width_px > 16384) fail("width_px", width_px, "must be in [16, 16384]");
  if (height_px < 16 || height_px > 16384) fail("height_px", height_px, "must be in [16, 16384]");
  intrinsics.validate();
  mask.validate();
  if (mask.type != vision::MaskType::kChessboard && !(mask.dot_diameter_m > 0.0)) {
    fail("mask.dot_diameter_m", mask.dot_diameter_m, "must be > 0 to render dots");
  }
  if (!(margin_pitches >= 0.0)) fail("margin_pitches", margin_pitches, "must be >= 0");
  if (!(lighting_variation >= 0.0 && lighting_variation < 1.0)) {
    fail("lighting_variation", lighting_variation, "must be in [0, 1)");
  }
  if (!(blur_sigma_px >= 0.0)) fail("blur_sigma_px", blur_sigma_px, "must be >= 0");
  if (!(noise_sigma_grey >= 0.0)) fail("noise_sigma_grey", noise_sigma_grey, "must be >= 0");
  if (stray_blobs < 0 || stray_blobs > 100) fail("stray_blobs", stray_blobs, "must be in [0, 100]");
  if (supersampling < 1 || supersampling > 64) {
    fail("supersampling", supersampling, "must be in [1, 64]");
  }
}

namespace {

/// The scene in the mask plane: reflectance at a point and the distance to the nearest edge.
class Scene {
 public:
  explicit Scene(const RenderSettings& s) : s_(s), m_(s.mask) {
    p_ = m_.pitch_m;
    r_ = 0.5 * m_.dot_diameter_m;
    r0_ = m_.type == vision::MaskType::kModifiedCircleGrid && m_.origin_dot_diameter_m > 0.0
              ? 0.5 * m_.origin_dot_diameter_m
              : r_;
    const double extra = m_.type == vision::MaskType::kChessboard ? 1.0 : 0.0;
    x0_ = -(s.margin_pitches + extra) * p_;
    y0_ = x0_;
    x1_ = (m_.cols - 1 + s.margin_pitches + extra) * p_;
    y1_ = (m_.rows - 1 + s.margin_pitches + extra) * p_;
    const double paper = s.inverted ? s.ink_grey : s.paper_grey;
    const double ink = s.inverted ? s.paper_grey : s.ink_grey;
    paper_ = paper;
    ink_ = ink;
  }

  /// Reflectance (grey level) at plane point (x, y) m; `edge` receives a lower bound of the
  /// distance (m) to the nearest change of reflectance.
  double value(double x, double y, double* edge) const {
    const double board_edge = std::min({x - x0_, x1_ - x, y - y0_, y1_ - y});
    if (board_edge < 0.0) {
      *edge = -board_edge;
      return s_.background_grey;
    }
    if (m_.type == vision::MaskType::kChessboard) {
      // Squares between the inner corners at integer multiples of the pitch, from -1 to cols.
      const double fx = x / p_;
      const double fy = y / p_;
      const double ix = std::floor(fx);
      const double iy = std::floor(fy);
      const bool inside = ix >= -1 && ix <= m_.cols - 1 && iy >= -1 && iy <= m_.rows - 1;
      if (!inside) {
        // In the white margin: distance to the square field.
        const double dx = std::max({-p_ - x, x - m_.cols * p_, 0.0});
        const double dy = std::max({-p_ - y, y - m_.rows * p_, 0.0});
        *edge = std::min(std::max(dx, dy), board_edge);
        return s_.paper_grey;
      }
      const double ex = std::min(fx - ix, ix + 1.0 - fx) * p_;
      const double ey = std::min(fy - iy, iy + 1.0 - fy) * p_;
      *edge = std::min({ex, ey, board_edge});
      const long parity = (static_cast<long>(ix) + static_cast<long>(iy)) & 1L;
      return parity == 0 ? s_.ink_grey : s_.paper_grey;
    }
    const double c = std::clamp(std::round(x / p_), 0.0, static_cast<double>(m_.cols - 1));
    const double r = std::clamp(std::round(y / p_), 0.0, static_cast<double>(m_.rows - 1));
    const bool origin = r == 0.0 && c == 0.0;
    // sqrt of the sum of squares, not std::hypot: no overflow at these magnitudes, and hypot's
    // care costs a third of the render time.
    const double ex = x - c * p_;
    const double ey = y - r * p_;
    const double d = std::sqrt(ex * ex + ey * ey) - (origin ? r0_ : r_);
    // The origin dot may reach past the nearest-point cell.
    const double d0 = std::sqrt(x * x + y * y) - r0_;
    if (d0 < 0.0) {
      *edge = std::min(-d0, board_edge);
      return ink_;
    }
    if (d < 0.0) {
      *edge = std::min(-d, board_edge);
      return ink_;
    }
    // Outside the nearest dot: the nearest other dot is at least half a pitch from the cell
    // border, which is at least min(d, ...) away; d0 covers the origin dot.
    *edge = std::min({d, d0, board_edge});
    return paper_;
  }

 private:
  const RenderSettings& s_;
  const vision::MaskSpec& m_;
  double p_ = 0.0;
  double r_ = 0.0;
  double r0_ = 0.0;
  double x0_ = 0.0, y0_ = 0.0, x1_ = 0.0, y1_ = 0.0;
  double paper_ = 0.0;
  double ink_ = 0.0;
};

/// Maps image points to the mask plane through the lens.
class Ray {
 public:
  Ray(const RenderSettings& s, const core::Pose& camera_T_mask) : k_(s.intrinsics) {
    Eigen::Matrix3d h;
    h.col(0) = camera_T_mask.linear().col(0);
    h.col(1) = camera_T_mask.linear().col(1);
    h.col(2) = camera_T_mask.translation();
    hinv_ = h.inverse();
  }
  /// Plane point hit by the ray through pixel position (u, v); false when the plane is not in
  /// front of the camera along that ray.
  bool to_plane(double u, double v, double* x, double* y) const {
    const Eigen::Vector2d n = vision::unproject_normalised(k_, {u, v});
    const Eigen::Vector3d q = hinv_ * Eigen::Vector3d(n.x(), n.y(), 1.0);
    if (!(q.z() > 1e-12)) return false;
    *x = q.x() / q.z();
    *y = q.y() / q.z();
    return true;
  }

 private:
  vision::PinholeIntrinsics k_;
  Eigen::Matrix3d hinv_;
};

}  // namespace

namespace {

/// The mask plane points of the pixel corners (u - 0.5, v - 0.5), row by row, (w + 1) x (h + 1).
struct PlaneCorners {
  int stride = 0;  ///< w + 1
  std::vector<double> x, y;
  std::vector<std::uint8_t> ok;  ///< the plane is in front of the camera along that corner's ray
};

PlaneCorners plane_corners(const Ray& ray, int w, int h) {
  PlaneCorners pc;
  pc.stride = w + 1;
  pc.x.resize(static_cast<std::size_t>(pc.stride) * static_cast<std::size_t>(h + 1));
  pc.y.resize(pc.x.size());
  pc.ok.resize(pc.x.size());
  for_rows(cv::Range(0, h + 1), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      for (int u = 0; u <= w; ++u) {
        const std::size_t k = static_cast<std::size_t>(v) * static_cast<std::size_t>(pc.stride) + static_cast<std::size_t>(u);
        pc.ok[k] = ray.to_plane(u - 0.5, v - 0.5, &pc.x[k], &pc.y[k]) ? 1 : 0;
      }
    }
  });
  return pc;
}

/// The value of a pixel whose footprint stays clear of every edge (it is uniform), from its
/// corners; nullopt when it is not (it is then supersampled).
std::optional<double> uniform_pixel(const Scene& scene, const PlaneCorners& pc, std::size_t k) {
  const std::size_t cw = static_cast<std::size_t>(pc.stride);
  const std::array<std::size_t, 4> corner{k, k + 1, k + cw, k + cw + 1};
  double mx = 0.0;
  double my = 0.0;
  for (const auto c : corner) {
    if (pc.ok[c] == 0) return std::nullopt;
    mx += 0.25 * pc.x[c];
    my += 0.25 * pc.y[c];
  }
  double footprint2 = 0.0;
  for (const auto c : corner) {
    const double dx = pc.x[c] - mx;
    const double dy = pc.y[c] - my;
    footprint2 = std::max(footprint2, dx * dx + dy * dy);
  }
  double edge = 0.0;
  const double val = scene.value(mx, my, &edge);
  if (edge > 1.5 * std::sqrt(footprint2)) return val;
  return std::nullopt;
}

/// The mean of n x n samples over the pixel (u, v).
double supersampled_pixel(const RenderSettings& s, const Scene& scene, const Ray& ray, int u, int v) {
  const int n = s.supersampling;
  double sum = 0.0;
  for (int a = 0; a < n; ++a) {
    for (int b = 0; b < n; ++b) {
      const double su = u - 0.5 + (b + 0.5) / n;
      const double sv = v - 0.5 + (a + 0.5) / n;
      double x = 0.0;
      double y = 0.0;
      double edge = 0.0;
      sum += ray.to_plane(su, sv, &x, &y) ? scene.value(x, y, &edge) : s.background_grey;
    }
  }
  return sum / (n * n);
}

/// The noise-free image (grey levels as doubles). Rows are independent (no random numbers here):
/// they render on OpenCV's thread pool.
cv::Mat shade(const RenderSettings& s, const Scene& scene, const Ray& ray) {
  const int w = s.width_px;
  const int h = s.height_px;
  const PlaneCorners pc = plane_corners(ray, w, h);
  cv::Mat img(h, w, CV_64F);
  for_rows(cv::Range(0, h), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      auto* row = img.ptr<double>(v);
      for (int u = 0; u < w; ++u) {
        const std::size_t k = static_cast<std::size_t>(v) * static_cast<std::size_t>(pc.stride) + static_cast<std::size_t>(u);
        const auto uniform = uniform_pixel(scene, pc, k);
        row[u] = uniform ? *uniform : supersampled_pixel(s, scene, ray, u, v);
      }
    }
  });
  return img;
}

/// Where each mask point projects (the ground truth), and the largest dot radius in pixels.
double project_truth(const RenderSettings& s, const core::Pose& camera_T_mask, std::vector<GroundTruthPoint>& truth) {
  const int w = s.width_px;
  const int h = s.height_px;
  truth.reserve(static_cast<std::size_t>(s.mask.point_count()));
  double max_radius_px = 0.0;
  for (int r = 0; r < s.mask.rows; ++r) {
    for (int c = 0; c < s.mask.cols; ++c) {
      const Eigen::Vector3d pc = camera_T_mask * s.mask.point_m(r, c);
      GroundTruthPoint g;
      g.row = r;
      g.col = c;
      if (pc.z() > 0.0) {
        const Eigen::Vector2d uv = vision::project(s.intrinsics, pc);
        g.u_px = uv.x();
        g.v_px = uv.y();
        g.visible = uv.x() >= -0.5 && uv.y() >= -0.5 && uv.x() <= w - 0.5 && uv.y() <= h - 0.5;
        max_radius_px = std::max(max_radius_px, s.intrinsics.fx_px * 0.5 * s.mask.pitch_m / pc.z());
      }
      truth.push_back(g);
    }
  }
  return max_radius_px;
}

/// One dark ellipse (centre bu, bv; semi-axes ra, rb; angle ang) blended into the image, 4 x 4
/// samples a pixel.
void paint_ellipse(const RenderSettings& s, cv::Mat& img, double bu, double bv, double ra, double rb, double ang) {
  const double ca = std::cos(ang);
  const double sa = std::sin(ang);
  const int u0 = std::max(0, static_cast<int>(bu - ra - 2));
  const int u1 = std::min(s.width_px - 1, static_cast<int>(bu + ra + 2));
  const int v0 = std::max(0, static_cast<int>(bv - ra - 2));
  const int v1 = std::min(s.height_px - 1, static_cast<int>(bv + ra + 2));
  for (int v = v0; v <= v1; ++v) {
    for (int u = u0; u <= u1; ++u) {
      int inside = 0;
      for (int a = 0; a < 4; ++a) {
        for (int b = 0; b < 4; ++b) {
          const double du = u - 0.5 + (b + 0.5) / 4.0 - bu;
          const double dv = v - 0.5 + (a + 0.5) / 4.0 - bv;
          const double e1 = (ca * du + sa * dv) / ra;
          const double e2 = (-sa * du + ca * dv) / rb;
          if (e1 * e1 + e2 * e2 <= 1.0) ++inside;
        }
      }
      double& px = img.at<double>(v, u);
      px += (s.ink_grey - px) * inside / 16.0;
    }
  }
}

/// Stray blobs: dark ellipses about a dot's size, at least a pitch away from every point.
void add_stray_blobs(const RenderSettings& s, const std::vector<GroundTruthPoint>& truth, double max_radius_px,
                     std::mt19937_64& rng, cv::Mat& img) {
  if (s.stray_blobs <= 0) return;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double dot_px =
      std::max(2.0, max_radius_px * (s.mask.dot_diameter_m > 0.0 ? s.mask.dot_diameter_m / s.mask.pitch_m : 0.5));
  int placed = 0;
  for (int attempt = 0; attempt < 200 * s.stray_blobs && placed < s.stray_blobs; ++attempt) {
    const double bu = uni(rng) * s.width_px;
    const double bv = uni(rng) * s.height_px;
    const double ra = dot_px * (0.6 + 0.8 * uni(rng));
    const double rb = ra * (0.6 + 0.4 * uni(rng));
    const double ang = uni(rng) * M_PI;
    bool clear = true;
    for (const auto& g : truth) {
      if (std::hypot(g.u_px - bu, g.v_px - bv) < 2.0 * max_radius_px + 2.0 * ra) clear = false;
    }
    if (!clear) continue;
    ++placed;
    paint_ellipse(s, img, bu, bv, ra, rb, ang);
  }
}

/// Uneven lighting: a linear ramp and a radial fall-off, normalised around the image centre.
void apply_lighting(const RenderSettings& s, cv::Mat& img) {
  if (!(s.lighting_variation > 0.0)) return;
  const int w = s.width_px;
  const int h = s.height_px;
  const double a = s.lighting_variation;
  const double half_diag2 = 0.25 * (static_cast<double>(w) * w + static_cast<double>(h) * h);
  for_rows(cv::Range(0, h), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      auto* row = img.ptr<double>(v);
      for (int u = 0; u < w; ++u) {
        const double du = u - 0.5 * (w - 1);
        const double dv = v - 0.5 * (h - 1);
        const double ramp = 1.0 + 0.5 * a * (du / w + 0.5 * dv / h);
        const double falloff = 1.0 - 0.5 * a * (du * du + dv * dv) / half_diag2;
        row[u] *= ramp * falloff;
      }
    }
  });
}

/// Sensor noise and quantisation: each row draws from its own generator, seeded from noise_seed
/// and the row, so rows render in parallel and the image depends on the seed alone.
vision::Image quantise_with_noise(const RenderSettings& s, const cv::Mat& img, std::uint64_t noise_seed) {
  const int w = s.width_px;
  vision::Image out = vision::make_mono_image(w, s.height_px);
  for_rows(cv::Range(0, s.height_px), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      std::mt19937_64 row_rng(noise_seed + 0x9E3779B97F4A7C15ULL * static_cast<std::uint64_t>(v + 1));
      std::normal_distribution<double> noise(0.0, s.noise_sigma_grey > 0.0 ? s.noise_sigma_grey : 1.0);
      const auto* row = img.ptr<double>(v);
      std::uint8_t* o = out.pixels.data() + static_cast<std::size_t>(v) * static_cast<std::size_t>(w);
      for (int u = 0; u < w; ++u) {
        double val = row[u];
        if (s.noise_sigma_grey > 0.0) val += noise(row_rng);
        o[u] = static_cast<std::uint8_t>(std::clamp(std::lround(val), 0L, 255L));
      }
    }
  });
  return out;
}

}  // namespace

RenderResult render_mask(const RenderSettings& s, const core::Pose& camera_T_mask) {
  s.validate();
  const Scene scene(s);
  const Ray ray(s, camera_T_mask);
  cv::Mat img = shade(s, scene, ray);
  RenderResult result;
  const double max_radius_px = project_truth(s, camera_T_mask, result.truth);
  std::mt19937_64 rng(s.seed);
  add_stray_blobs(s, result.truth, max_radius_px, rng, img);
  apply_lighting(s, img);
  if (s.blur_sigma_px > 0.0) {
    cv::GaussianBlur(img, img, cv::Size(0, 0), s.blur_sigma_px, s.blur_sigma_px, cv::BORDER_REPLICATE);
  }
  result.image = quantise_with_noise(s, img, rng());
  return result;
}

core::Pose look_at_mask(const vision::MaskSpec& mask, double distance_m, double tilt_deg,
                        double azimuth_deg, double roll_deg) {
  const double deg = M_PI / 180.0;
  const Eigen::Vector3d axis(std::cos(azimuth_deg * deg), std::sin(azimuth_deg * deg), 0.0);
  const Eigen::Matrix3d r = Eigen::AngleAxisd(roll_deg * deg, Eigen::Vector3d::UnitZ()).matrix() *
                            Eigen::AngleAxisd(tilt_deg * deg, axis).matrix();
  const Eigen::Vector3d centre(0.5 * (mask.cols - 1) * mask.pitch_m,
                               0.5 * (mask.rows - 1) * mask.pitch_m, 0.0);
  const Eigen::Vector3d t = Eigen::Vector3d(0.0, 0.0, distance_m) - r * centre;
  return core::make_pose(r, t);
}

void write_ground_truth(const RenderResult& result, const RenderSettings& s,
                        const core::Pose& camera_T_mask, const std::filesystem::path& path) {
  nlohmann::json j;
  j["format"] = "handeye-render-truth/1";
  j["image_size_px"] = {s.width_px, s.height_px};
  j["intrinsics"] = {{"fx_px", s.intrinsics.fx_px}, {"fy_px", s.intrinsics.fy_px},
                     {"cx_px", s.intrinsics.cx_px}, {"cy_px", s.intrinsics.cy_px},
                     {"k1", s.intrinsics.k1},       {"k2", s.intrinsics.k2}};
  j["mask"] = {{"type", std::string(vision::to_string(s.mask.type))},
               {"rows", s.mask.rows},
               {"cols", s.mask.cols},
               {"pitch_m", s.mask.pitch_m},
               {"dot_diameter_m", s.mask.dot_diameter_m},
               {"origin_dot_diameter_m", s.mask.origin_dot_diameter_m}};
  j["camera_T_mask"] = io::pose_to_json(camera_T_mask);
  j["render"] = {{"inverted", s.inverted},
                 {"blur_sigma_px", s.blur_sigma_px},
                 {"noise_sigma_grey", s.noise_sigma_grey},
                 {"lighting_variation", s.lighting_variation},
                 {"stray_blobs", s.stray_blobs},
                 {"seed", s.seed},
                 {"supersampling", s.supersampling}};
  nlohmann::json points = nlohmann::json::array();
  for (const auto& g : result.truth) {
    points.push_back({{"row", g.row},
                      {"col", g.col},
                      {"u_px", g.u_px},
                      {"v_px", g.v_px},
                      {"visible", g.visible}});
  }
  j["points"] = points;
  std::ofstream out(path);
  if (!out) throw std::runtime_error("cannot write ground truth '" + path.string() + "'");
  out << j.dump(1) << '\n';
  if (!out) throw std::runtime_error("cannot write ground truth '" + path.string() + "'");
}

}  // namespace handeye::sim
