// The camera model of an import and each view's points and camera pose (import_steps.hpp).
#include <algorithm>
#include <set>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "handeye/core/calibrate.hpp"
#include "import_steps.hpp"

namespace handeye::cli::importer {

std::optional<std::pair<int, int>> image_size_of(const std::filesystem::path& image, std::string& reason);

namespace {

std::string fixed(double v, int digits) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(digits);
  s << v;
  return s.str();
}

bool any_view(const Samples& s, bool (*pred)(const SampleView&)) { return std::any_of(s.views.begin(), s.views.end(), pred); }

void resolve_size(const ImportArgs& a, const CameraHints& file, const Samples& s, CameraSetup& c) {
  std::optional<std::pair<int, int>> size = a.image_size_px;
  std::string from = "--image-size-px";
  if (!size && file.image_size_px) size = file.image_size_px, from = file.source;
  if (!size && s.camera.image_size_px) size = s.camera.image_size_px, from = s.camera.source.empty() ? "the samples" : s.camera.source;
  if (!size) {
    for (const SampleView& v : s.views) {
      if (!v.seen.image) continue;
      std::string reason;
      size = image_size_of(*v.seen.image, reason);
      if (!size) throw std::invalid_argument(reason);
      from = v.seen.image->filename().string();
      break;
    }
  }
  if (!size) throw std::invalid_argument("the image size is needed: --image-size-px W,H or --camera FILE (image_width, image_height)");
  if (size->first < 1 || size->second < 1) throw std::invalid_argument("the image size must be positive (from " + from + ")");
  c.width_px = size->first;
  c.height_px = size->second;
  c.report.push_back("image " + std::to_string(c.width_px) + " x " + std::to_string(c.height_px) + " px (" + from + ")");
}

void resolve_intrinsics(const ImportArgs& a, const CameraHints& file, const Samples& s, CameraSetup& c) {
  const CameraHints& h = file.fx_px ? file : s.camera;
  if (a.principal_point_px) {
    c.camera.principal_point_px = *a.principal_point_px;
    c.report.push_back("principal point (--principal-point-px)");
  } else if (h.principal_point_px) {
    c.camera.principal_point_px = *h.principal_point_px;
    c.report.push_back("principal point (" + h.source + ")");
  } else {
    c.camera.principal_point_px = Eigen::Vector2d((c.width_px - 1) / 2.0, (c.height_px - 1) / 2.0);
    c.report.push_back("principal point at the image centre (nothing gives it: solve with --free-principal-point)");
  }
  if (a.focal_length_px) {
    c.camera.focal_length_px = *a.focal_length_px;
    c.focal_known = true;
    c.report.push_back("focal length " + fixed(*a.focal_length_px, 1) + " px (--focal-length-px)");
  } else if (h.fx_px) {
    c.camera.focal_length_px = *h.fy_px;
    c.focal_known = true;
    c.report.push_back("focal length " + fixed(*h.fy_px, 1) + " px (" + h.source + ")");
    if (std::abs(*h.fx_px / *h.fy_px - 1.0) > 1e-3) {
      c.camera.scale_factor_x = *h.fx_px / *h.fy_px;
      c.report.push_back("fx / fy = " + fixed(c.camera.scale_factor_x, 5) + " (scale_factor_x)");
    }
  }
  if (h.distortion_k1_k2) {
    c.report.push_back("lens distortion k1 " + fixed(h.distortion_k1_k2->x(), 4) + ", k2 " + fixed(h.distortion_k1_k2->y(), 4) +
                       " (" + h.source + ") is not carried by handeye-session/1: detected points are as distorted as "
                       "the images, solve with --free-distortion");
  }
}

core::View as_view(const std::vector<core::PointObservation>& pts) {
  core::View v;
  v.points = pts;
  return v;
}

// The focal length from the views that observe it (tilted): their median.
double estimate_focal(const std::vector<ViewResult>& views, const core::MaskSpec& mask, CameraSetup& c) {
  std::vector<double> f;
  core::CameraModel guess = c.camera;
  guess.focal_length_px = std::max(c.width_px, c.height_px);
  for (const ViewResult& v : views) {
    if (!v.points || v.reconstructed) continue;
    try {
      const core::SingleViewPose pose = core::single_view_pose(as_view(*v.points), mask, guess, false);
      if (pose.focal_observable && pose.focal_length_px > 0) f.push_back(pose.focal_length_px);
    } catch (const core::CalibrationError&) {  // this view tells nothing of the focal length
    }
  }
  if (f.empty()) {
    throw std::invalid_argument("the focal length is not known and no view is tilted enough to estimate it: "
                                "--focal-length-px F or --camera FILE");
  }
  std::nth_element(f.begin(), f.begin() + static_cast<long>(f.size() / 2), f.end());
  const double f0 = f[f.size() / 2];
  c.report.push_back("focal length " + fixed(f0, 1) + " px estimated (median over " + std::to_string(f.size()) +
                     " tilted views; the solve refines it)");
  return f0;
}

// Points of the mask, laid in the recorded target frame (point (0, 0) at its origin), projected
// through the pinhole without distortion: what the other tool's pose says the camera saw. Only a
// 3 x 3 subgrid (corners, edge middles, centre): the points are exact projections of one pose, so
// a view carries 6 numbers whatever their count: taken as independent, its 2N coordinates would
// make the stddevs sqrt(N / 3) too small (sqrt(3) with 9 points, the fewest the line-based linear
// stage takes; 5.8 with a 10 x 10 grid). The solver's per-view pose corrections absorb that.
void reconstruct(const core::Pose& camera_T_target, const core::MaskSpec& mask, const CameraSetup& c, ViewResult& r) {
  std::vector<core::PointObservation> pts;
  core::CameraModel pinhole = c.camera;
  pinhole.k1 = pinhole.k2 = 0.0;
  const std::set<int> rows = {0, mask.rows / 2, mask.rows - 1}, cols = {0, mask.cols / 2, mask.cols - 1};
  int outside = 0;
  for (int row : rows) {
    for (int col : cols) {
      const Eigen::Vector3d p = camera_T_target * mask.point_m(row, col);
      const Eigen::Vector2d px = p.z() > 0 ? pinhole.project(p) : Eigen::Vector2d(-1, -1);
      if (px.x() < 0 || px.y() < 0 || px.x() > c.width_px - 1 || px.y() > c.height_px - 1) {
        ++outside;
        continue;
      }
      pts.push_back({row, col, px});
    }
  }
  if (outside > 0) {
    std::ostringstream s;
    s << "skipped: the recorded target pose puts " << outside << " of the mask's corners, edge middles and centre outside the "
      << "image or behind the camera (target origin at " << fixed(camera_T_target.translation().z(), 3)
      << " m along the optical axis: check --rows, --cols, --pitch and the intrinsics)";
    r.note = s.str();
    return;
  }
  r.points = std::move(pts);
  r.mask_T_camera = camera_T_target.inverse();
  r.reconstructed = true;
  r.note = "reconstructed: points projected from the recorded target pose, not detected (a solve's standard deviations are "
           "about 1.7 times too small for these views)";
}

}  // namespace

CameraSetup resolve_camera(const ImportArgs& a, const Samples& s) {
  CameraSetup c;
  CameraHints file;
  if (a.camera_file) file = read_camera_file(*a.camera_file);
  resolve_size(a, file, s, c);
  resolve_intrinsics(a, file, s, c);
  const bool pose_only = any_view(s, [](const SampleView& v) { return !v.seen.points && !v.seen.image; });
  if (pose_only && !c.focal_known) {
    throw std::invalid_argument("some views hold only the target's pose recorded by the other tool: projecting the mask "
                                "needs the camera's focal length (--focal-length-px F or --camera FILE)");
  }
  return c;
}

std::vector<ViewResult> observe_views(const ImportArgs& a, const Samples& s, const io::Session& mask_session, CameraSetup& c) {
  std::vector<ViewResult> out(s.views.size());
  for (std::size_t k = 0; k < s.views.size(); ++k) {
    const Observation& seen = s.views[k].seen;
    ViewResult& r = out[k];
    if (seen.points) {
      r.points = seen.points;
    } else if (seen.image) {
      std::string reason;
      if (a.detector) r.points = a.detector(*seen.image, mask_session, reason);
      else reason = "this build cannot detect the mask in images";
      r.note = r.points ? "points detected at import in " + seen.image->filename().string() : reason;
    } else if (seen.camera_T_target) {
      reconstruct(*seen.camera_T_target, mask_session.mask, c, r);
    }
  }
  if (!c.focal_known) c.camera.focal_length_px = estimate_focal(out, mask_session.mask, c);
  for (ViewResult& r : out) {
    if (!r.points || r.reconstructed) continue;
    try {
      r.mask_T_camera = core::single_view_pose(as_view(*r.points), mask_session.mask, c.camera, true).mask_T_camera;
    } catch (const core::CalibrationError& e) {
      r.note += (r.note.empty() ? "" : "; ") + std::string("no camera pose for the convention check: ") + e.what();
    }
  }
  return out;
}

std::vector<Eigen::Vector3d> mask_probe_points(const core::MaskSpec& m) {
  return {m.point_m(0, 0), m.point_m(0, m.cols - 1), m.point_m(m.rows - 1, 0), m.point_m(m.rows - 1, m.cols - 1),
          0.5 * (m.point_m(0, 0) + m.point_m(m.rows - 1, m.cols - 1))};
}

}  // namespace handeye::cli::importer
