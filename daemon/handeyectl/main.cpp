// handeyectl: the command-line client of handeyed, and the offline solver.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <unistd.h>

#include <chrono>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "handeye/cli/client.hpp"
#include "handeye/cli/commands.hpp"
#include "handeye/cli/progress.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/io/pose_json.hpp"
#include "import_command.hpp"

namespace {

Eigen::Vector3d parse_point(const std::string& s) {
  Eigen::Vector3d p;
  char c1 = 0, c2 = 0;
  std::istringstream in(s);
  if (!(in >> p.x() >> c1 >> p.y() >> c2 >> p.z()) || c1 != ',' || c2 != ',') {
    throw std::invalid_argument("point \"" + s + "\": expected x,y,z in metres");
  }
  return p;
}

using nlohmann::json;

/// The offline commands: solve, simulate, detect, compare, teach-mask, report (import has its own).
struct OfflineCommands {
  handeye::cli::SolveArgs solve;
  std::string solve_dir, solve_out, solve_truth;
  bool fix_focal = false, linear_only = false;
  handeye::cli::SimulateArgs sim;
  std::string sim_dir;
  handeye::cli::DetectArgs det;
  std::string det_image, det_overlay;
  std::string cmp_result, cmp_truth;
  std::string p0, px, pxy;
  handeye::cli::ReportArgs rep;
  std::string rep_input, rep_output, rep_session;
  CLI::App *s = nullptr, *m = nullptr, *dt = nullptr, *cmp = nullptr, *teach = nullptr, *report = nullptr;

  void add(CLI::App& app) {
    add_solve(app);
    add_simulate(app);
    add_detect(app);
    cmp = app.add_subcommand("compare", "Print a result (handeye-result/1) next to a ground truth (handeye-truth/1)");
    cmp->add_option("RESULT", cmp_result)->required();
    cmp->add_option("TRUTH", cmp_truth)->required();
    teach = app.add_subcommand("teach-mask", "base_T_mask from three taught points (tool tip on the mask origin, on +x, in the x-y plane)");
    teach->add_option("ORIGIN", p0, "x,y,z (m) of the mask origin, point (0, 0)")->required();
    teach->add_option("XPOINT", px, "x,y,z (m) of a point along +x (increasing col)")->required();
    teach->add_option("XYPOINT", pxy, "x,y,z (m) of a point in the x-y plane on the +y side")->required();
    add_report(app);
  }

  void add_solve(CLI::App& app) {
    s = app.add_subcommand("solve", "Solve a recorded session: DIR/session.json -> result JSON on stdout");
    s->add_option("DIR", solve_dir, "Directory holding session.json (or the file itself)")->required();
    s->add_option("-o,--output", solve_out, "Also write the result to this file (atomic replace)");
    s->add_option("--truth", solve_truth, "Compare with a ground-truth file (handeye-truth/1) on stderr");
    s->add_flag("--fix-focal-length", fix_focal, "Hold the focal length at the session's value");
    s->add_flag("--free-principal-point", solve.estimate_principal_point, "Estimate the principal point too");
    s->add_flag("--free-distortion", solve.estimate_distortion, "Estimate radial distortion k1, k2 too");
    s->add_flag("--free-aspect", solve.estimate_aspect, "Estimate the horizontal scale factor S_x too (fx != fy)");
    s->add_flag("--linear-only", linear_only, "Stop after the paper's linear stage");
    s->add_option("--huber", solve.huber_threshold_px, "Huber threshold (px); 0: automatic, 1e9: plain least squares")
        ->check(CLI::NonNegativeNumber);
  }

  void add_simulate(CLI::App& app) {
    m = app.add_subcommand("simulate", "Write a synthetic session with known ground truth");
    m->add_option("DIR", sim_dir, "Output directory (session.json, truth.json)")->required();
    m->add_option("--plan", sim.plan, "translations (taught mask) or tilted (mask pose unknown)")
        ->check(CLI::IsMember({"translations", "tilted"}));
    m->add_option("--noise", sim.pixel_noise_px, "Pixel noise (px, Gaussian per coordinate)")->check(CLI::NonNegativeNumber);
    m->add_option("--views", sim.views, "Number of views")->check(CLI::Range(1, 1000));
    m->add_option("--spin", sim.camera_spin_deg, "Camera spin about its axis at the start pose (deg)");
    m->add_option("--seed", sim.seed, "Random seed");
    m->add_option("--setup", sim.setup, "eye_in_hand (camera on the flange) or eye_to_hand (camera fixed, mask on the flange)")
        ->check(CLI::IsMember({"eye_in_hand", "eye_to_hand"}));
  }

  void add_detect(CLI::App& app) {
    dt = app.add_subcommand("detect", "Detect the mask in an image: points as JSON, optionally an overlay PNG");
    dt->add_option("IMAGE", det_image, "Image file")->required();
    dt->add_option("--mask", det.mask_type, "dot_grid, modified_circle_grid or chessboard");
    dt->add_option("--rows", det.rows, "Points per column")->required();
    dt->add_option("--cols", det.cols, "Points per row")->required();
    dt->add_option("--pitch", det.pitch_m, "Point spacing (m)")->required();
    dt->add_option("--overlay", det_overlay, "Write the frame with every point, its label and the mask axes drawn");
  }

  void add_report(CLI::App& app) {
    report = app.add_subcommand("report", "Write the calibration report: one self-contained HTML page with plots");
    report->add_option("RESULT_OR_SESSION", rep_input, "A result file (handeye-result/1), or a session directory (solved first)")
        ->required();
    report->add_option("-o,--output", rep_output, "The HTML file to write")->required();
    report->add_option("--session", rep_session, "The result's session (directory or session.json), when not found beside it");
    report->add_option("--base-frame", rep.frames.base, "Frame names in the exports shown (as export.*_frame)");
    report->add_option("--flange-frame", rep.frames.flange);
    report->add_option("--camera-frame", rep.frames.camera);
    report->add_option("--mask-frame", rep.frames.mask);
  }

  /// The chosen offline command's exit status; nullopt when a daemon request was chosen.
  std::optional<int> run() {
    if (*s) {
      solve.session = solve_dir;
      if (!solve_out.empty()) solve.output = solve_out;
      if (!solve_truth.empty()) solve.truth = solve_truth;
      solve.estimate_focal_length = !fix_focal;
      solve.refine = !linear_only;
      solve.detector = handeye::cli::default_image_detector();
      return handeye::cli::run_solve(solve, std::cout, std::cerr);
    }
    if (*m) {
      sim.directory = sim_dir;
      return handeye::cli::run_simulate(sim, std::cout, std::cerr);
    }
    if (*cmp) return handeye::cli::run_compare(cmp_result, cmp_truth, std::cout, std::cerr);
    if (*report) {
      rep.input = rep_input;
      rep.output = rep_output;
      if (!rep_session.empty()) rep.session = rep_session;
      rep.detector = handeye::cli::default_image_detector();
      return handeye::cli::run_report(rep, std::cout, std::cerr);
    }
    if (*dt) {
      det.image = det_image;
      if (!det_overlay.empty()) det.overlay = det_overlay;
      return handeye::cli::run_detect(det, std::cout, std::cerr);
    }
    if (*teach) {
      const handeye::core::Pose T = handeye::core::frame_from_three_points(parse_point(p0), parse_point(px), parse_point(pxy));
      std::cout << json{{"base_T_mask", handeye::io::pose_to_json(T)}}.dump(2) << "\n";
      return 0;
    }
    return std::nullopt;
  }
};

/// The requests to the daemon, and how the client waits for and shows their answers.
struct DaemonCommands {
  std::string jog_frame = "base";
  std::vector<double> jog_t{0, 0, 0}, jog_r{0, 0, 0};
  double jog_speed = 0.0;
  std::string overlay;
  bool detach = false;
  int verify_views = 0;  // 0: not given, the daemon's verify.views
  std::string result_format = "json";
  std::string export_format = "json", export_name;

  void add(CLI::App& app) {
    app.add_subcommand("status", "Daemon, robot link and camera state");
    app.add_subcommand("pose", "The flange pose in the base frame");
    auto* jog = app.add_subcommand("jog", "A relative Cartesian move within the jog limits");
    jog->add_option("--frame", jog_frame, "base or tool")->check(CLI::IsMember({"base", "tool"}));
    jog->add_option("--translation", jog_t, "dx dy dz (m)")->expected(3);
    jog->add_option("--rotation", jog_r, "rx ry rz (deg, rotation vector)")->expected(3);
    jog->add_option("--speed", jog_speed, "m/s (default: the configured procedure speed)");
    auto* grab = app.add_subcommand("grab", "Grab a frame and detect the mask");
    grab->add_option("--overlay", overlay, "Write the frame with the detection drawn (a file name under the state directory's exports/)");
    auto* cal = app.add_subcommand("calibrate", "Run the calibration procedure, showing progress (Ctrl-C aborts it)");
    cal->add_flag("--detach", detach, "Start it and return: it keeps running when this client goes (follow it with watch)");
    auto* ver = app.add_subcommand("verify", "Check the stored result on new views: holds, or drifted (exit 1); Ctrl-C aborts it");
    ver->add_option("--views", verify_views, "How many views the calibration did not use (default: the daemon's verify.views, 4)")->check(CLI::Range(1, 20));
    app.add_subcommand("abort", "Stop the robot now: abort a calibration, stop a jog, drop queued jogs");
    app.add_subcommand("stop", "The same as abort");
    app.add_subcommand("watch", "Follow every calibration's progress, whoever started it (Ctrl-C ends)");
    auto* result = app.add_subcommand("result", "The stored result");
    result->add_option("--format", result_format, "json, ros, urdf or opencv")->check(CLI::IsMember({"json", "ros", "urdf", "opencv"}));
    app.add_subcommand("history", "Stored results, oldest first");
    auto* exp = app.add_subcommand("export", "Write the result in a format under the state directory's exports/");
    exp->add_option("--format", export_format, "json, ros, urdf or opencv")->check(CLI::IsMember({"json", "ros", "urdf", "opencv"}));
    exp->add_option("--name", export_name, "File name");
  }

  /// The request line for the command `name`.
  [[nodiscard]] json request(const std::string& name) const {
    json req;
    req["cmd"] = name;
    if (name == "jog") {
      req["frame"] = jog_frame;
      req["translation_m"] = jog_t;
      req["rotation_deg"] = jog_r;
      if (jog_speed > 0) req["speed_m_s"] = jog_speed;
    } else if (name == "grab" && !overlay.empty()) {
      req["overlay"] = overlay;
    } else if (name == "result") {
      req["format"] = result_format;
    } else if (name == "export") {
      req["format"] = export_format;
      if (!export_name.empty()) req["name"] = export_name;
    }
    if (name == "calibrate" && detach) req["detach"] = true;
    if (name == "verify" && verify_views > 0) req["views"] = verify_views;
    return req;
  }

  /// Sends the request for `name` and shows its answers: a progress bar for calibrate on a
  /// terminal, otherwise each line described (or as JSON with --json).
  int run(const std::string& name, handeye::cli::ClientOptions client, bool raw_json) const {
    const json req = request(name);
    // What moves the robot is aborted on Ctrl-C; closing the connection would stop it too.
    client.abort_on_interrupt = (name == "calibrate" && !detach) || name == "jog" || name == "verify";
    client.until_accepted = name == "calibrate" && detach;
    if (name == "calibrate" || name == "verify") client.timeout = std::chrono::milliseconds(120000);
    if (name == "watch") client.timeout = std::chrono::milliseconds(24L * 3600 * 1000);
    // On a terminal, calibrate draws its progress bar in place; elsewhere, or with --json, lines.
    if (name == "calibrate" && !detach && !raw_json && ::isatty(STDOUT_FILENO) == 1) {
      using Clock = std::chrono::steady_clock;
      handeye::cli::TerminalProgress display(
          std::cout, [] { return handeye::cli::terminal_columns(STDOUT_FILENO); },
          [] { return std::chrono::duration<double>(Clock::now().time_since_epoch()).count(); });
      std::ostream& err = display.messages(std::cerr);
      return handeye::cli::request(client, req.dump(), [&](const std::string& line) { display.on_line(line); }, err);
    }
    return handeye::cli::request(client, req.dump(), [&](const std::string& line) {
      std::cout << (raw_json ? line : handeye::cli::describe_line(line)) << std::endl;
    }, std::cerr);
  }
};

/// How to reach the daemon: --socket, or --tcp with --token-file; --json.
struct Connection {
  handeye::cli::ClientOptions client;
  std::string socket_path = client.socket.string();
  std::string tcp_target, token_file;
  bool raw_json = false;

  void add(CLI::App& app) {
    auto* socket_opt = app.add_option("--socket", socket_path, "handeyed's control socket");
    auto* tcp_opt = app.add_option("--tcp", tcp_target, "handeyed's TCP listener, HOST:PORT ([IPV6]:PORT), instead of --socket");
    auto* token_opt = app.add_option("--token-file", token_file, "With --tcp: the file holding the token (sent first)");
    tcp_opt->excludes(socket_opt);
    tcp_opt->needs(token_opt);
    token_opt->needs(tcp_opt);
    app.add_flag("--json", raw_json, "Print the daemon's JSON lines as they come");
  }

  [[nodiscard]] handeye::cli::ClientOptions options() const {
    handeye::cli::ClientOptions c = client;
    c.socket = socket_path;
    c.tcp = tcp_target;
    c.token_file = token_file;
    return c;
  }
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"handeyectl: camera-to-flange calibration (handeyed client and offline solver)"};
  app.require_subcommand(1);
  Connection connection;
  connection.add(app);
  OfflineCommands offline;
  offline.add(app);
  handeye::ctl::ImportCommand import_command(app);
  DaemonCommands daemon;
  daemon.add(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : handeye::cli::kExitUsage;
  }
  try {
    if (const auto rc = offline.run()) return *rc;
    if (import_command.chosen()) return import_command.run(std::cout, std::cerr);
    return daemon.run(app.get_subcommands().front()->get_name(), connection.options(), connection.raw_json);
  } catch (const std::exception& e) {
    std::cerr << "handeyectl: " << e.what() << "\n";
    return handeye::cli::kExitDataError;
  }
}
