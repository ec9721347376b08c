// `handeyectl import`: read, observe, decide the convention, write, report (import.hpp).
#include "handeye/cli/import.hpp"

#include <cmath>
#include <iomanip>
#include <ostream>
#include <sstream>

#include "document.hpp"
#include "import_steps.hpp"
#include "samples.hpp"

namespace handeye::cli {

namespace {

using importer::ConventionDecision;
using importer::DetectionVerdict;
using importer::RankedReading;

std::string mm(double m, int digits = 2) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << m * 1e3 << " mm";
  return s.str();
}

std::string figures(const RankedReading& r) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(3) << r.figures.mask_rms_m * 1e3 << " mm at the mask (rotation "
    << r.figures.rotation_rms_deg << " deg, translation " << r.figures.translation_rms_m * 1e3 << " mm RMS over "
    << r.figures.views << " views)";
  return s.str();
}

std::string reading(const RankedReading& r) {
  std::string s = "\"" + r.conventions.front().describe() + "\"";
  if (r.conventions.size() > 1) s += " (and " + std::to_string(r.conventions.size() - 1) + " equivalent on these data)";
  return s;
}

// Which flags choose between two readings.
std::string flags_between(const importer::Convention& a, const importer::Convention& b) {
  std::string f;
  auto add = [&](const char* flag) { f += (f.empty() ? "" : ", ") + std::string(flag); };
  if (a.rotation != b.rotation || !(a.euler == b.euler)) {
    if (a.rotation == importer::RotationForm::kQuaternionXyzw || a.rotation == importer::RotationForm::kQuaternionWxyz) add("--quaternion-order");
    else if (a.rotation == importer::RotationForm::kMatrix || a.rotation == importer::RotationForm::kMatrixTransposed) add("--matrix-layout");
    else add("--euler");
  }
  if (a.angle != b.angle) add("--angle-units");
  if (a.length != b.length) add("--units");
  if (a.direction != b.direction) add("--inverse-poses / --no-inverse-poses");
  return f.empty() ? "the flags" : f;
}

bool mask_from_args(const ImportArgs& a, io::Session& s, std::ostream& err) {
  try {
    s.mask.type = core::parse_mask_type(a.mask_type);
  } catch (const std::invalid_argument&) {
    err << "handeyectl import: --mask: unknown mask type \"" << a.mask_type << "\" (dot_grid, modified_circle_grid or chessboard)\n";
    return false;
  }
  if (a.rows < 2 || a.cols < 2 || !(a.pitch_m > 0) || !std::isfinite(a.pitch_m)) {
    err << "handeyectl import: --rows and --cols must be >= 2 and --pitch > 0 (the mask's geometry is needed)\n";
    return false;
  }
  s.mask.rows = a.rows;
  s.mask.cols = a.cols;
  s.mask.pitch_m = a.pitch_m;
  return true;
}

// The conventions in force: what the format states, overridden by the flags.
importer::ConventionConstraints in_force(const importer::Samples& s, const ImportArgs& a) {
  importer::ConventionConstraints c = s.stated;
  const importer::ConventionConstraints& f = a.forced;
  if (f.rotation) c.rotation = f.rotation, c.euler.reset();
  if (f.euler) c.euler = f.euler;
  if (f.angle) c.angle = f.angle;
  if (f.length) c.length = f.length;
  if (f.direction) c.direction = f.direction;
  return c;
}

// Flags that cannot apply to rotations of this many numbers.
std::string flag_mismatch(const importer::ConventionConstraints& f, int arity) {
  using importer::RotationForm;
  if (!f.rotation) return "";
  const bool quat = *f.rotation == RotationForm::kQuaternionXyzw || *f.rotation == RotationForm::kQuaternionWxyz;
  const bool matrix = *f.rotation == RotationForm::kMatrix || *f.rotation == RotationForm::kMatrixTransposed;
  if (quat && arity != 4) return "--quaternion-order: the rotations have " + std::to_string(arity) + " numbers, not 4";
  if (matrix && arity != 9) return "--matrix-layout: the rotations have " + std::to_string(arity) + " numbers, not 9";
  if (!quat && !matrix && arity != 3) return "--euler: the rotations have " + std::to_string(arity) + " numbers, not 3";
  return "";
}

// The other set-up's samples, as they look read as `setup`, and the flag that reads them right.
std::string other_setup_hint(core::Setup setup) {
  return setup == core::Setup::kEyeInHand
             ? "eye-to-hand samples (camera fixed in the cell, mask on the flange) look like this: import them with --setup eye_to_hand"
             : "eye-in-hand samples (camera on the flange, mask fixed in the cell) look like this: import them with --setup eye_in_hand";
}

void print_refusal(const ConventionDecision& d, const importer::DetectionOptions& opt, core::Setup setup, std::ostream& err) {
  const RankedReading& best = d.best();
  err << "handeyectl import: robot pose convention " << importer::to_string(d.verdict) << ": ";
  if (d.verdict == DetectionVerdict::kAmbiguous) {
    const RankedReading& next = d.ranked[static_cast<std::size_t>(d.runner_up)];
    err << "the data cannot tell\n  " << reading(best) << ": " << figures(best) << "\nfrom\n  " << reading(next) << ": "
        << figures(next) << "\n(margin " << std::setprecision(3) << d.margin << ", at least " << opt.min_margin
        << " needed). Choose with " << flags_between(best.conventions.front(), next.conventions.front())
        << "; views that rotate the flange about two axes and translate it in three directions tell them apart.\n";
  } else if (d.verdict == DetectionVerdict::kContradicted) {
    const RankedReading& other = d.ranked[static_cast<std::size_t>(d.contradicting)];
    err << "what the format states,\n  " << reading(best) << ": " << figures(best) << "\nfits far worse than\n  "
        << reading(other) << ": " << figures(other) << "\n";
    if (best.conventions.front().direction != other.conventions.front().direction) {
      err << "The poses fit as the inverse of what the format says (read as " << core::to_string(setup) << "): "
          << other_setup_hint(setup) << ".\n";
    }
    err << "Override with " << flags_between(best.conventions.front(), other.conventions.front()) << " if you are sure.\n";
  } else {
    err << "no convention tried makes the robot poses fit the views: the best,\n  " << reading(best) << ", leaves "
        << figures(best) << " (at most " << mm(opt.max_mask_rms_m, 1) << " accepted).\n"
        << "Check the mask geometry (--rows, --cols, --pitch), that each pose belongs to its view, the camera, and "
           "the set-up (--setup eye_in_hand or eye_to_hand).\n";
  }
}

core::Setup other_setup(core::Setup s) { return s == core::Setup::kEyeInHand ? core::Setup::kEyeToHand : core::Setup::kEyeInHand; }

// A data set of one set-up read as the other with inverted poses fits just as well; only the sizes
// tell: what the flange carries (the camera in eye_in_hand, the mask in eye_to_hand) then sits
// metres from the flange while what is fixed in the cell is at the base's origin.
std::string setup_suspicion(const RankedReading& r, core::Setup setup) {
  const bool in_hand = setup == core::Setup::kEyeInHand;
  // The figures hold the camera's mount and the mask's mount (setup.hpp).
  const core::Pose& carried = in_hand ? r.figures.flange_T_camera : r.figures.base_T_mask;
  const core::Pose& fixed = in_hand ? r.figures.base_T_mask : r.figures.flange_T_camera;
  const double on_flange = carried.translation().norm(), in_cell = fixed.translation().norm();
  if (!r.figures.two_rotation_axes || on_flange <= 0.5 || on_flange <= 2 * in_cell) return "";
  return "this reading puts the " + std::string(in_hand ? "camera " : "mask ") + mm(on_flange, 0) + " from the flange and the " +
         (in_hand ? "mask " : "camera ") + mm(in_cell, 0) + " from the base: " +
         (in_hand ? "eye-to-hand samples (camera fixed in the cell) read as eye-in-hand" : "eye-in-hand samples (camera on the flange) read as eye-to-hand") +
         " look like this";
}

struct Decided {
  importer::Convention convention;
  std::vector<std::string> warnings;
};

// Refuses (returns nullopt, message on err) or returns the reading to write.
std::optional<Decided> decide(const ConventionDecision& d, const ImportArgs& a, core::Setup setup, std::ostream& err) {
  if (d.chosen < 0) {
    err << "handeyectl import: no convention obeys the flags given\n";
    return std::nullopt;
  }
  Decided out{d.best().conventions.front(), {}};
  if (d.verdict == DetectionVerdict::kContradicted) {
    const RankedReading& other = d.ranked[static_cast<std::size_t>(d.contradicting)];
    if (importer::satisfies(other.conventions.front(), a.forced)) {
      print_refusal(d, a.detection, setup, err);
      return std::nullopt;
    }
    out.warnings.push_back("the flags force " + reading(d.best()) + " although " + reading(other) + " fits better (" +
                           figures(other) + ")");
    if (!(d.best().figures.mask_rms_m <= a.detection.max_mask_rms_m)) {
      ConventionDecision forced = d;
      forced.verdict = DetectionVerdict::kInconsistent;
      print_refusal(forced, a.detection, setup, err);
      return std::nullopt;
    }
  } else if (d.verdict != DetectionVerdict::kChosen) {
    print_refusal(d, a.detection, setup, err);
    return std::nullopt;
  }
  const std::string eth = setup_suspicion(d.best(), setup);
  if (!eth.empty()) {
    if (!a.forced.direction) {
      err << "handeyectl import: " << eth << ". If the set-up really is " << core::to_string(setup)
          << ", confirm the poses' direction with --inverse-poses or --no-inverse-poses; otherwise import with --setup "
          << core::to_string(other_setup(setup)) << ".\n";
      return std::nullopt;
    }
    out.warnings.push_back(eth);
  }
  return out;
}

bool any_forced(const importer::ConventionConstraints& f) {
  return f.rotation || f.euler || f.angle || f.length || f.direction;
}

void print_decision(const ConventionDecision& d, const importer::Samples& s, const ImportArgs& a, core::Setup setup, std::ostream& out) {
  const RankedReading& best = d.best();
  out << "set-up: " << core::to_string(setup)
      << (a.setup ? "  [stated by --setup]\n" : s.setup ? "  [stated by the format]\n" : "  [the default: --setup eye_to_hand for a camera fixed in the cell]\n");
  out << "robot poses: " << best.conventions.front().describe();
  if (d.runner_up >= 0) out << "  [detected]\n";
  else out << (any_forced(a.forced) ? "  [stated by the flags]\n" : "  [stated by the format]\n");
  for (const auto& why : s.stated_why) out << "  stated: " << why << "\n";
  out << "  leaves " << figures(best) << "\n";
  if (d.runner_up >= 0) {
    const RankedReading& next = d.ranked[static_cast<std::size_t>(d.runner_up)];
    out << "  next best " << reading(next) << ": " << figures(next) << "\n  margin " << std::fixed << std::setprecision(1)
        << d.margin << "x\n";
  }
  int shown = 0;
  for (std::size_t g = 0; g < d.ranked.size() && shown < 2; ++g) {
    if (d.ranked[g].allowed) continue;
    out << "  excluded by the format or flags: " << reading(d.ranked[g]) << ": " << figures(d.ranked[g]) << "\n";
    ++shown;
  }
  if (s.named_direction && *s.named_direction != best.conventions.front().direction) {
    out << "  note: the file's key names say "
        << (*s.named_direction == importer::PoseDirection::kBaseTFlange ? "gripper2base (base_T_flange)" : "base2gripper (flange_T_base)")
        << "; the data say otherwise\n";
  }
  if (!best.figures.two_rotation_axes) {
    out << "  note: the " << (setup == core::Setup::kEyeInHand ? "camera" : "mask") << " never rotates about two axes: "
        << io::flange_mount_name(setup) << "'s translation cannot be checked here\n";
  }
}

}  // namespace

std::optional<SampleFormat> parse_sample_format(std::string_view n) {
  if (n == "opencv") return SampleFormat::kOpenCv;
  if (n == "matrices") return SampleFormat::kMatrices;
  if (n == "csv") return SampleFormat::kCsv;
  if (n == "easy_handeye2") return SampleFormat::kEasyHandeye2;
  if (n == "moveit") return SampleFormat::kMoveIt;
  if (n == "visp") return SampleFormat::kVisp;
  return std::nullopt;
}

std::string to_string(SampleFormat f) {
  switch (f) {
    case SampleFormat::kOpenCv: return "opencv";
    case SampleFormat::kMatrices: return "matrices";
    case SampleFormat::kCsv: return "csv";
    case SampleFormat::kEasyHandeye2: return "easy_handeye2";
    case SampleFormat::kMoveIt: return "moveit";
    case SampleFormat::kVisp: return "visp";
  }
  return "?";
}

namespace {

// --setup, else what the format states, else eye_in_hand.
core::Setup importer_setup(const ImportArgs& a, const importer::Samples& s) {
  if (a.setup) return *a.setup;
  return s.setup.value_or(core::Setup::kEyeInHand);
}

struct Observed {
  importer::Samples samples;
  importer::CameraSetup camera;
  std::vector<importer::ViewResult> views;
};

// Reading and observing; nullopt with the message on err and the status set.
std::optional<Observed> observe(const ImportArgs& a, const io::Session& mask_session, int& status, std::ostream& err) {
  try {
    Observed o;
    o.samples = importer::read_samples(a.format, a.source, {mask_session.mask, a.images_dir});
    o.camera = importer::resolve_camera(a, o.samples);
    o.views = importer::observe_views(a, o.samples, mask_session, o.camera);
    return o;
  } catch (const importer::UnreadableInput& e) {
    err << "handeyectl import: " << e.what() << "\n";
    status = kExitNoInput;
  } catch (const io::InputError& e) {
    err << "handeyectl import: " << e.what() << "\n";
    status = kExitDataError;
  } catch (const std::invalid_argument& e) {
    err << "handeyectl import: " << a.source.string() << ": " << e.what() << "\n";
    status = kExitDataError;
  } catch (const std::exception& e) {  // a reader's own bug must still not crash the program
    err << "handeyectl import: " << a.source.string() << ": cannot be read: " << e.what() << "\n";
    status = kExitSoftware;
  }
  return std::nullopt;
}

io::Session build_session(const ImportArgs& a, const Observed& o, const io::Session& mask_session, const importer::Convention& c,
                          std::vector<std::string>& comments, ImportOutcome& outcome) {
  io::Session s = mask_session;
  s.setup = importer_setup(a, o.samples);
  s.image_width_px = o.camera.width_px;
  s.image_height_px = o.camera.height_px;
  s.camera = o.camera.camera;
  if (a.flange_pose_sigma) {
    s.flange_translation_sigma_m = a.flange_pose_sigma->first;
    s.flange_rotation_sigma_deg = a.flange_pose_sigma->second;
  }
  for (std::size_t k = 0; k < o.views.size(); ++k) {
    const importer::ViewResult& r = o.views[k];
    const importer::SampleView& v = o.samples.views[k];
    if (!r.points && !v.seen.image) continue;  // noted by detection_input
    io::SessionView sv;
    sv.base_T_flange = importer::apply_convention(v.robot, c);
    sv.points = r.points;
    sv.image = v.seen.image;
    s.views.push_back(std::move(sv));
    comments.push_back(v.label + (r.note.empty() ? "" : ": " + r.note));
    if (r.reconstructed) ++outcome.views_reconstructed;
  }
  return s;
}

}  // namespace

namespace {

// The robot poses and camera poses the decision rests on (views with a camera pose), or nullopt
// with the message on err and the status set.
struct DetectionInput {
  std::vector<importer::RawPose> raw;
  std::vector<core::Pose> mask_T_camera;
  int arity = 0;
  bool rows_known = true;
};

std::optional<DetectionInput> detection_input(const Observed& o, const ImportArgs& a, ImportOutcome& outcome, std::ostream& err) {
  DetectionInput in;
  in.arity = static_cast<int>(o.samples.views.front().robot.rotation.size());
  for (std::size_t k = 0; k < o.views.size(); ++k) {
    const importer::RawPose& r = o.samples.views[k].robot;
    if (static_cast<int>(r.rotation.size()) != in.arity) {
      err << "handeyectl import: " << r.origin.text() << ": " << r.rotation.size() << " rotation numbers, the first view has " << in.arity << "\n";
      outcome.exit_status = kExitDataError;
      return std::nullopt;
    }
    in.rows_known = in.rows_known && r.rows_known;
    if (!o.views[k].mask_T_camera) {
      const bool dropped = !o.views[k].points && !o.samples.views[k].seen.image;
      outcome.notes.push_back(o.samples.views[k].label + ": " + o.views[k].note +
                              (dropped ? " (left out of the session)" : " (kept, not used to decide the convention)"));
      continue;
    }
    in.raw.push_back(r);
    in.mask_T_camera.push_back(*o.views[k].mask_T_camera);
  }
  if (const std::string m = flag_mismatch(a.forced, in.arity); !m.empty()) {
    err << "handeyectl import: " << m << "\n";
    outcome.exit_status = kExitUsage;
    return std::nullopt;
  }
  if (in.raw.empty()) {
    err << "handeyectl import: " << a.source.string() << ": no view gives a camera pose";
    for (std::size_t k = 0; k < o.views.size() && k < 3; ++k) err << (k ? "; " : " (") << o.samples.views[k].label << ": " << o.views[k].note;
    err << ")\n";
    outcome.exit_status = kExitDataError;
    return std::nullopt;
  }
  return in;
}

void print_report(const ImportOutcome& outcome, const Observed& o, const ImportArgs& a, bool copied, std::ostream& out) {
  const core::Setup setup = importer_setup(a, o.samples);
  out << "handeyectl import " << to_string(a.format) << ": " << outcome.views_read << " views read from " << a.source.string() << "\n";
  for (const auto& line : o.camera.report) out << "camera: " << line << "\n";
  print_decision(*outcome.decision, o.samples, a, setup, out);
  for (const auto& n : outcome.notes) out << "note: " << n << "\n";
  out << "wrote " << outcome.session_file.string() << ": " << outcome.views_written << " views";
  if (outcome.views_reconstructed > 0) {
    out << " (" << outcome.views_reconstructed << " reconstructed from the recorded target poses: 9 points each, exact "
        << "projections, so a solve's pixel residual measures how the robot and the recorded poses disagree, not "
        << "detection noise, and its standard deviations are about 1.7 (sqrt 3) times too small; solve with "
        << "--fix-focal-length)";
  }
  out << (copied ? ", images copied" : "") << "\n";
}

}  // namespace

ImportOutcome import_samples(const ImportArgs& a, std::ostream& out, std::ostream& err) {
  ImportOutcome outcome;
  io::Session mask_session;
  if (!mask_from_args(a, mask_session, err)) {
    outcome.exit_status = kExitUsage;
    return outcome;
  }
  const auto observed = observe(a, mask_session, outcome.exit_status, err);
  if (!observed) return outcome;
  const Observed& o = *observed;
  outcome.views_read = static_cast<int>(o.samples.views.size());
  const auto in = detection_input(o, a, outcome, err);
  if (!in) return outcome;
  const core::Setup setup = importer_setup(a, o.samples);
  outcome.decision = importer::detect_convention(in->raw, in->mask_T_camera, importer::mask_probe_points(mask_session.mask),
                                                 importer::candidate_conventions(in->arity, in->rows_known),
                                                 in_force(o.samples, a), a.detection, setup);
  outcome.setup = setup;
  const auto decided = decide(*outcome.decision, a, setup, err);
  if (!decided) {
    outcome.exit_status = kExitDataError;
    return outcome;
  }
  std::vector<std::string> comments;
  io::Session session = build_session(a, o, mask_session, decided->convention, comments, outcome);
  std::ostringstream comment;
  comment << "imported by handeyectl import " << to_string(a.format) << " from " << a.source.string()
          << "; " << core::to_string(setup) << "; robot poses read as " << decided->convention.describe() << ", leaving " << figures(outcome.decision->best());
  bool copied = false;
  try {
    outcome.session_file = importer::write_session(a, session, comments, comment.str(), copied);
  } catch (const std::exception& e) {
    err << "handeyectl import: " << e.what() << "\n";
    outcome.exit_status = kExitCantCreate;
    return outcome;
  }
  outcome.chosen = decided->convention;
  outcome.views_written = static_cast<int>(session.views.size());
  for (const auto& n : o.samples.notes) outcome.notes.push_back(n);
  for (const auto& w : decided->warnings) outcome.notes.push_back("warning: " + w);
  print_report(outcome, o, a, copied, out);
  outcome.exit_status = kExitOk;
  return outcome;
}

int run_import(const ImportArgs& args, std::ostream& out, std::ostream& err) { return import_samples(args, out, err).exit_status; }

}  // namespace handeye::cli
