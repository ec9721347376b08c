// handeye-sim: the simulated cell in one process, speaking the real protocols on loopback: a
// robot controller serving Modbus/TCP (sim/robot) or the PiPER CAN protocol on a Unix
// SOCK_SEQPACKET socket (struct can_frame packets, can_server.hpp), and a GigE Vision camera
// (sim/camera, Aravis's fake camera) whose frames render the mask from the robot's true flange
// pose. Writes the ground truth (handeye-truth/1) and runs until SIGTERM/SIGINT or its lifetime ends.
// Camera faults on signals: SIGUSR1 takes the camera off the network, or brings it back as after a
// power cycle (a stall of any length); SIGUSR2 restarts it.
#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <atomic>
#include <csignal>
#include <iostream>
#include <filesystem>
#include <sstream>
#include <cmath>
#include <optional>
#include <thread>

#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/pose_json.hpp"
#include "handeye/modbus/register_map.hpp"
#include "handeye/sim/cell_scene.hpp"
#include "handeye/sim/gige_camera.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/sim/sim_robot.hpp"
#include "handeye/sim/still_scene_frames.hpp"
#include "can_server.hpp"

namespace {
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }
std::atomic<int> g_camera_toggles{0};   // SIGUSR1: off the network / back
std::atomic<int> g_camera_restarts{0};  // SIGUSR2: restart
void on_usr1(int) { g_camera_toggles.fetch_add(1); }
void on_usr2(int) { g_camera_restarts.fetch_add(1); }
static_assert(std::atomic<int>::is_always_lock_free, "signal handlers need a lock-free counter");

// The camera faults asked for by signal since the last call.
void apply_camera_faults(handeye::sim::SimGigECamera& camera) {
  for (int n = g_camera_toggles.exchange(0); n > 0; --n) {
    if (camera.online()) {
      camera.go_offline();
      std::cout << "handeye-sim: camera " << camera.address() << " off the network (SIGUSR1)" << std::endl;
    } else {
      camera.come_back();
      std::cout << "handeye-sim: camera " << camera.address() << " back, as after a power cycle (SIGUSR1)" << std::endl;
    }
  }
  if (g_camera_restarts.exchange(0) > 0) {
    camera.restart();
    std::cout << "handeye-sim: camera " << camera.address() << " restarted (SIGUSR2)" << std::endl;
  }
}

using namespace handeye;

/// The command line.
struct Options {
  int port = 1502;
  std::string preset_file;
  std::string link = "modbus";
  std::string can_socket = "can.sock";
  std::string camera_address = "127.0.0.1";
  std::string truth_file;
  double lifetime_s = 600;
  double noise_grey = 2.0;
  double pose_noise_m = 1e-5, pose_noise_deg = 0.001;
  double arm_repeatability_m = 0.0, arm_repeatability_deg = 0.0, joint_offset_sigma_deg = 0.0;
  unsigned long long seed = 1;
  std::string daemon_config;
  std::string state_dir = "state";
  bool unknown_mask = false;
  int views = 0;
  double packet_loss = 0.0;
  bool render_on_trigger = false;
  std::vector<double> knock;
  std::string record_file;
  std::string setup = "eye_in_hand";
  [[nodiscard]] core::Setup cell_setup() const { return *core::setup_from_string(setup); }
  [[nodiscard]] bool can_link() const { return link == "can"; }
};

void add_link_options(CLI::App& app, Options& o) {
  app.add_option("--port", o.port, "Modbus/TCP port on 127.0.0.1 (0: pick one)")->check(CLI::Range(0, 65535));
  app.add_option("--map", o.preset_file, "Register map (TOML preset file; --link modbus)");
  app.add_option("--link", o.link, "Robot link: modbus (Modbus/TCP) or can (PiPER CAN frames on --can-socket)")
      ->check(CLI::IsMember({"modbus", "can"}));
  app.add_option("--can-socket", o.can_socket, "Unix SOCK_SEQPACKET socket path of the CAN link");
  app.add_option("--camera-address", o.camera_address, "Loopback address of the GigE camera (127.x.y.z)");
  app.add_option("--truth", o.truth_file, "Write the ground truth here (handeye-truth/1)");
  app.add_option("--lifetime", o.lifetime_s, "Stop by itself after this many seconds")->check(CLI::Range(1.0, 86400.0));
  app.add_option("--record", o.record_file, "At exit, write every command the robot received here (JSON)");
  app.add_option("--setup", o.setup,
                 "eye_in_hand: the camera on the flange looks at a mask on the table; eye_to_hand: a camera fixed in the "
                 "cell looks at a mask the flange carries")
      ->check(CLI::IsMember({"eye_in_hand", "eye_to_hand"}));
}

void add_error_options(CLI::App& app, Options& o) {
  app.add_option("--noise-grey", o.noise_grey, "Sensor noise (grey levels)")->check(CLI::NonNegativeNumber);
  app.add_option("--pose-noise-m", o.pose_noise_m, "Reported flange position noise (m, per axis)")->check(CLI::NonNegativeNumber);
  app.add_option("--pose-noise-deg", o.pose_noise_deg, "Reported flange rotation noise (deg)")->check(CLI::NonNegativeNumber);
  app.add_option("--pose-error-m", o.arm_repeatability_m,
                 "The arm's repeatability: each move comes to rest off by this much per axis (m, sigma); not declared in "
                 "--daemon-config")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--pose-error-deg", o.arm_repeatability_deg,
                 "The arm's orientation repeatability per move (deg, sigma per axis); not declared in --daemon-config")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--joint-offset-deg", o.joint_offset_sigma_deg,
                 "Kinematic error: encoder zero offsets of a six-axis arm drawn with this sigma (deg) from --seed; the "
                 "controller reports its nominal model's pose; not declared in --daemon-config")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", o.seed, "Random seed");
  app.add_option("--packet-loss", o.packet_loss, "Drop each GigE Vision stream packet with this probability (the camera never resends)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_flag("--render-on-trigger", o.render_on_trigger,
               "Render each frame when it is triggered, never ahead while the arm rests (a frame then costs a render)");
  app.add_option("--knock", o.knock,
                 "The camera mount knocked: the true flange_T_camera (base_T_camera with --setup eye_to_hand) moved by rx ry rz "
                 "(deg, about the mount's axes) and tx ty tz (mm) "
                 "from the cell's (the written configuration and the truth file say where it now is)")
      ->expected(6);
}

void add_config_options(CLI::App& app, Options& o) {
  app.add_option("--daemon-config", o.daemon_config, "Write a handeyed configuration for this cell here");
  app.add_option("--state-dir", o.state_dir, "state_dir of that configuration");
  app.add_flag("--unknown-mask", o.unknown_mask, "In that configuration, leave the mask's pose (base_T_mask, flange_T_mask) out (tilted plan)");
  app.add_option("--views", o.views, "In that configuration, procedure.views (default 18, 24 with --unknown-mask)")->check(CLI::Range(3, 200));
}

/// A start-up failure: what to print and the exit status (sysexits).
struct Failure {
  std::string message;
  int status;
};

/// The cell. eye_in_hand: mask on the table, camera on the flange looking down at it from 0.35 m.
/// eye_to_hand: a camera fixed above the table looking down, the mask on the flange turned up
/// towards it, 0.35 m below it at the start.
struct Cell {
  core::Setup setup = core::Setup::kEyeInHand;
  core::Pose mounted;          ///< the camera's mount as drawn (the start pose and the guess derive from it)
  core::Pose flange_T_camera;  ///< the true camera mount (mounted, knocked when asked): base_T_camera in eye_to_hand
  core::Pose base_T_mask;      ///< the mask's mount: flange_T_mask in eye_to_hand
  core::Pose start_base_T_flange;
  /// What the camera sees with the flange at base_T_flange.
  [[nodiscard]] core::Pose camera_T_mask(const core::Pose& base_T_flange) const {
    return core::camera_T_mask_of(setup, base_T_flange, flange_T_camera, base_T_mask);
  }
};

Eigen::Matrix<double, 6, 1> knock_of(const std::vector<double>& knock) {
  Eigen::Matrix<double, 6, 1> d = Eigen::Matrix<double, 6, 1>::Zero();
  for (std::size_t i = 0; i < knock.size(); ++i) d[static_cast<Eigen::Index>(i)] = i < 3 ? knock[i] * M_PI / 180 : knock[i] * 1e-3;
  return d;
}

/// The eye_to_hand cell: the camera 0.85 m above the base's xy plane looking down; the mask on the
/// flange 45 mm out along the flange's z axis, its face (its -z side) turned away from the flange.
/// At the start the camera sees it as the eye_in_hand camera sees its mask.
Cell make_eye_to_hand_cell(const std::vector<double>& knock) {
  Cell cell;
  cell.setup = core::Setup::kEyeToHand;
  cell.mounted = core::make_pose(core::axis_rotation(core::Axis::kX, M_PI) * core::axis_rotation(core::Axis::kZ, 0.25) *
                                     core::axis_rotation(core::Axis::kY, 3.0 * M_PI / 180),
                                 {0.55, 0.05, 0.85});
  cell.flange_T_camera = core::perturb_left(cell.mounted, knock_of(knock));
  cell.base_T_mask = core::make_pose(core::axis_rotation(core::Axis::kX, M_PI) * core::axis_rotation(core::Axis::kZ, -0.4), {0.012, -0.018, 0.045});
  const core::Pose start_camera_T_mask = core::make_pose(Eigen::Matrix3d::Identity(), {-0.08, -0.06, 0.35});
  cell.start_base_T_flange = cell.mounted * start_camera_T_mask * cell.base_T_mask.inverse();
  return cell;
}

Cell make_cell(const std::vector<double>& knock, core::Setup setup) {
  if (setup == core::Setup::kEyeToHand) return make_eye_to_hand_cell(knock);
  Cell cell;
  cell.mounted = core::make_pose(
      core::euler_to_matrix(Eigen::Vector3d(91.0, 2.0, -1.5) * M_PI / 180, core::kIntrinsicZYX), {0.035, -0.02, 0.075});
  const Eigen::Matrix<double, 6, 1> knock_delta = knock_of(knock);
  // The cell's start pose and the configuration's guess stay those of the mount before the knock
  // (the robot is where it was, the camera is not).
  cell.flange_T_camera = core::perturb_left(cell.mounted, knock_delta);
  cell.base_T_mask =
      core::make_pose(core::axis_rotation(core::Axis::kX, M_PI) * core::axis_rotation(core::Axis::kZ, 0.2), {0.5, 0.05, 0.0});
  const Eigen::Vector3d centre = cell.base_T_mask * Eigen::Vector3d(0.08, 0.06, 0);
  const core::Pose start_camera = core::make_pose(cell.base_T_mask.linear(), centre - 0.35 * cell.base_T_mask.linear().col(2));
  cell.start_base_T_flange = start_camera * cell.mounted.inverse();
  return cell;
}

/// The simulated robot's settings (the register map is loaded for --link modbus).
sim::SimRobotConfig robot_config(const Options& o, const Cell& cell) {
  sim::SimRobotConfig sc;
  if (!o.can_link()) {
    if (o.preset_file.empty()) throw Failure{"--map: required with --link modbus", 64};
    try {
      sc.map = modbus::load_register_map(o.preset_file);
    } catch (const std::exception& e) {
      throw Failure{std::string("--map: ") + e.what(), 66};
    }
  }
  sc.port = o.port;
  sc.initial_base_T_flange = cell.start_base_T_flange;
  sc.noise_translation_m = o.pose_noise_m;
  sc.noise_rotation_rad = o.pose_noise_deg * M_PI / 180;
  sc.max_accel_m_s2 = 2.0;
  sc.seed = o.seed;
  sc.arm_error.repeatability_m = o.arm_repeatability_m;
  sc.arm_error.repeatability_deg = o.arm_repeatability_deg;
  sc.arm_error.joint_offset_deg = sim::ArmError::draw_joint_offsets_deg(o.joint_offset_sigma_deg, o.seed);
  sc.arm_error.seed = o.seed;
  if (sim::ArmError(sc.arm_error).enabled()) {
    const auto& j = sc.arm_error.joint_offset_deg;
    spdlog::info("robot: undeclared arm error: repeatability {} m / {} deg per move, joint offsets [{:.4f}, {:.4f}, {:.4f}, "
                 "{:.4f}, {:.4f}, {:.4f}] deg",
                 o.arm_repeatability_m, o.arm_repeatability_deg, j[0], j[1], j[2], j[3], j[4], j[5]);
  }
  sc.max_lifetime = std::chrono::milliseconds(static_cast<long long>(o.lifetime_s * 1000));
  return sc;
}

/// One simulated robot or the other, behind the few calls the cell needs of it.
class CellRobot {
 public:
  CellRobot(const Options& o, const sim::SimRobotConfig& sc) {
    if (!o.can_link()) {
      modbus_ = std::make_unique<sim::SimRobot>(sc);
      port_ = modbus_->start();
      return;
    }
    sim::SimCanConfig cc;
    cc.initial_base_T_flange = sc.initial_base_T_flange;
    cc.noise_translation_m = sc.noise_translation_m;
    cc.noise_rotation_rad = sc.noise_rotation_rad;
    cc.arm_error = sc.arm_error;
    cc.max_accel_m_s2 = sc.max_accel_m_s2;
    cc.seed = sc.seed;
    cc.max_lifetime = sc.max_lifetime;
    try {
      can_ = std::make_unique<sim::SimCanServer>(cc, o.can_socket);
    } catch (const std::exception& e) {
      throw Failure{std::string("--can-socket: ") + e.what(), 71};
    }
    can_->start();
  }
  [[nodiscard]] int port() const { return port_; }  ///< the Modbus/TCP port bound (0 for CAN)
  [[nodiscard]] bool running() const { return can_ || modbus_->running(); }
  [[nodiscard]] core::Pose true_base_T_flange() const {
    return can_ ? can_->true_base_T_flange() : modbus_->true_base_T_flange();
  }
  [[nodiscard]] std::optional<core::Pose> resting_base_T_flange() const {
    return can_ ? can_->resting_base_T_flange() : modbus_->resting_base_T_flange();
  }
  [[nodiscard]] sim::MotionTotals completed_motion() const {
    return can_ ? can_->completed_motion() : modbus_->completed_motion();
  }
  [[nodiscard]] std::vector<sim::CommandRecord> commands() const { return can_ ? can_->commands() : modbus_->commands(); }
  void stop() { can_ ? can_->stop() : modbus_->stop(); }

 private:
  std::unique_ptr<sim::SimRobot> modbus_;
  std::unique_ptr<sim::SimCanServer> can_;
  int port_ = 0;
};

/// The GigE camera whose frames show the mask from the flange's true pose when the frame is taken.
/// While the arm rests (or settles towards where it will rest) that image is rendered ahead, so
/// that a frame costs about what a real camera's does (exposure and transfer) instead of a render.
class CellCamera {
 public:
  CellCamera(const Options& o, const Cell& cell, const CellRobot& robot) : cell_(cell), robot_(robot) {
    rs_ = sim::cell_render_settings();
    rs_.noise_sigma_grey = o.noise_grey;
    rs_.seed = o.seed;
    try {
      camera_ = std::make_unique<sim::SimGigECamera>(rs_.width_px, rs_.height_px, "HANDEYE-SIM-0", o.camera_address);
    } catch (const std::exception& e) {
      throw Failure{std::string("camera: ") + e.what(), 69};
    }
    camera_->set_packet_loss(o.packet_loss);
    if (o.render_on_trigger) {
      camera_->set_frame_source([this, frame_seed = o.seed]() mutable { return render(at(robot_.true_base_T_flange()), frame_seed++); });
      return;
    }
    frames_ = std::make_unique<sim::StillSceneFrames>(
        [this] { return at(robot_.true_base_T_flange()); },
        [this]() -> std::optional<core::Pose> {
          const auto rest = robot_.resting_base_T_flange();
          if (!rest) return std::nullopt;
          return at(*rest);
        },
        [this](const core::Pose& camera_T_mask, std::uint64_t frame_seed) { return render(camera_T_mask, frame_seed); }, o.seed);
    camera_->set_frame_source([this] { return frames_->frame(); });
  }
  ~CellCamera() {
    camera_.reset();  // no more frames asked for, then the frames it asked
    frames_.reset();
  }
  CellCamera(const CellCamera&) = delete;
  CellCamera& operator=(const CellCamera&) = delete;

  [[nodiscard]] const sim::RenderSettings& render_settings() const { return rs_; }
  sim::SimGigECamera& camera() { return *camera_; }
  void log_frame_stats() const {
    if (!frames_) return;
    const auto st = frames_->stats();
    spdlog::info("camera frames: {} from images prepared while the arm rested, {} rendered when asked, {} prepared and discarded",
                 st.handed_prepared, st.rendered_on_demand, st.discarded);
  }

 private:
  [[nodiscard]] core::Pose at(const core::Pose& base_T_flange) const { return cell_.camera_T_mask(base_T_flange); }
  [[nodiscard]] vision::Image render(const core::Pose& camera_T_mask, std::uint64_t frame_seed) const {
    sim::RenderSettings s = rs_;
    s.seed = frame_seed;
    return sim::render_mask(s, camera_T_mask).image;
  }

  const Cell& cell_;
  const CellRobot& robot_;
  sim::RenderSettings rs_;
  std::unique_ptr<sim::StillSceneFrames> frames_;  // destroyed after the camera that asks it
  std::unique_ptr<sim::SimGigECamera> camera_;
};

void write_truth(const std::string& file, const Cell& cell) {
  io::Truth t;
  t.setup = cell.setup;
  t.flange_T_camera = cell.flange_T_camera;
  t.base_T_mask = cell.base_T_mask;
  t.camera.focal_length_px = 1000.0;
  t.camera.principal_point_px = {511.5, 383.5};
  io::write_file_atomic(file, io::truth_to_json(t));
}

std::string toml_vector(const Eigen::VectorXd& v) {
  std::ostringstream o;
  o.precision(17);
  o << "[";
  for (int i = 0; i < v.size(); ++i) o << (i ? ", " : "") << v[i];
  o << "]";
  return o.str();
}

std::string toml_pose(const core::Pose& p) {
  return "{ translation_m = " + toml_vector(p.translation()) + ", quaternion_xyzw = " +
         toml_vector(core::matrix_to_quaternion_xyzw(p.linear())) + " }";
}

/// [robot]: the link, and the reported-pose noise the daemon is told (the link's resolution added).
std::string robot_section(const Options& o, int port) {
  std::ostringstream c;
  if (o.can_link()) {
    c << "[robot]\nlink = \"can\"\ncan_socket = \"" << std::filesystem::absolute(o.can_socket).string()
      << "\"\n# the simulator's reported-pose noise plus PiPER's resolution (0.001 mm, 0.001 deg)\npose_sigma_m = "
      << std::sqrt(o.pose_noise_m * o.pose_noise_m + 1e-12 / 12)
      << "\npose_sigma_deg = " << std::sqrt(o.pose_noise_deg * o.pose_noise_deg + 1e-6 / 12) << "\n\n";
  } else {
    c << "[robot]\nlink = \"modbus\"\nmap = \"" << std::filesystem::absolute(o.preset_file).string() << "\"\nhost = \"127.0.0.1\"\nport = " << port
      << "\n# the simulator's reported-pose noise plus the generic map's resolution (1e-6 m, 1e-6 rad)\npose_sigma_m = "
      << std::sqrt(o.pose_noise_m * o.pose_noise_m + 1e-12 / 12)
      << "\npose_sigma_deg = " << std::sqrt(o.pose_noise_deg * o.pose_noise_deg + std::pow(1e-6 * 180 / M_PI, 2) / 12) << "\n\n";
  }
  return c.str();
}

/// A handeyed configuration for this cell.
void write_daemon_config(const Options& o, const Cell& cell, int port, const sim::RenderSettings& rs) {
  const Eigen::Vector3d st = cell.start_base_T_flange.translation();
  // The mounting guess a drawing would give: 4 mm and 2 degrees off the truth.
  const core::Pose guess =
      core::perturb_left(cell.mounted, (Eigen::Matrix<double, 6, 1>() << 0.0, 0.02, 0.025, 0.004, -0.003, 0.0).finished());
  std::ostringstream c;
  c << "# handeyed configuration for the simulated cell (written by handeye-sim)\nsetup = \"" << core::to_string(cell.setup) << "\"\n"
    << robot_section(o, port);
  c << "[camera]\nkind = \"gige\"\naddress = \"" << o.camera_address << "\"\ntrigger = \"software\"\nwidth_px = " << rs.width_px << "\nheight_px = " << rs.height_px
    << "\nfocal_length_px = 980.0  # the lens's nominal value; the calibration estimates it\nprincipal_point_px = [511.5, 383.5]\n\n"
    << "[mask]\ntype = \"modified_circle_grid\"\nrows = 7\ncols = 9\npitch_m = 0.02\ndot_diameter_m = 0.008\norigin_dot_diameter_m = 0.013\n";
  if (!o.unknown_mask) c << core::mask_mount_name(cell.setup) << " = " << toml_pose(cell.base_T_mask) << "\n";
  c << "\n[procedure]\nviews = " << (o.views > 0 ? o.views : o.unknown_mask ? 24 : 18) << "\ntranslation_m = 0.07\ntilt_deg = 25\nspeed_m_s = 0.2\nsettle_ms = 100\nmin_views = "
    << (o.views > 0 ? std::min(6, o.views) : 6) << "\n"
    << core::camera_mount_name(cell.setup) << "_guess = " << toml_pose(guess) << "\n\n"
    << "[limits]\nworkspace_min_m = " << toml_vector(st - Eigen::Vector3d(0.35, 0.35, 0.35)) << "\nworkspace_max_m = "
    << toml_vector(st + Eigen::Vector3d(0.35, 0.35, 0.35)) << "\nmax_distance_from_start_m = 0.3\nmax_rotation_from_start_deg = 40\nmax_speed_m_s = 0.25\n\n"
    << "[storage]\nstate_dir = \"" << o.state_dir << "\"\n\n[control]\nsocket = \"control.sock\"\n";
  io::write_file_atomic(o.daemon_config, c.str());
}

/// Every command the robot received (handeye-sim-commands/1).
void write_record(const std::string& file, const std::vector<sim::CommandRecord>& commands) {
  nlohmann::ordered_json list = nlohmann::ordered_json::array();
  for (const auto& c : commands) {
    const char* kind = c.kind == sim::CommandRecord::Kind::kMove ? "move" : c.kind == sim::CommandRecord::Kind::kStop ? "stop" : "unknown";
    nlohmann::ordered_json e{{"kind", kind}, {"speed_m_s", c.speed_m_s}};
    const nlohmann::ordered_json pose = io::pose_to_json(c.base_T_flange);
    for (const auto& item : pose.items()) e[item.key()] = item.value();
    list.push_back(std::move(e));
  }
  const nlohmann::ordered_json doc{{"format", "handeye-sim-commands/1"}, {"commands", std::move(list)}};
  io::write_file_atomic(file, doc.dump(1) + "\n");
}

void announce(const Options& o, int port) {
  if (o.can_link()) {
    std::cout << "handeye-sim: robot CAN (PiPER frames) on " << o.can_socket << ", GigE camera on " << o.camera_address;
  } else {
    std::cout << "handeye-sim: robot Modbus/TCP on 127.0.0.1:" << port << ", GigE camera on " << o.camera_address;
  }
  if (o.packet_loss > 0) std::cout << " (dropping " << o.packet_loss << " of its stream packets)";
  std::cout << std::endl;
}

/// Runs the cell until a signal, its lifetime or the robot's end; then writes the record.
int run_cell(const Options& o) {
  const Cell cell = make_cell(o.knock, o.cell_setup());
  CellRobot robot(o, robot_config(o, cell));
  {
    CellCamera camera(o, cell, robot);
    if (!o.truth_file.empty()) write_truth(o.truth_file, cell);
    if (!o.daemon_config.empty()) write_daemon_config(o, cell, robot.port(), camera.render_settings());
    std::signal(SIGTERM, on_signal);
    std::signal(SIGINT, on_signal);
    announce(o, robot.port());
    const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<long long>(o.lifetime_s * 1000));
    while (!g_stop && std::chrono::steady_clock::now() < until && robot.running()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      try {
        apply_camera_faults(camera.camera());
      } catch (const std::exception& e) {
        std::cerr << "handeye-sim: camera: " << e.what() << std::endl;
      }
    }
    camera.log_frame_stats();
    const sim::MotionTotals motion = robot.completed_motion();
    spdlog::info("robot: {} moves completed in {:.3f} s of motion (command received to in position and settled)", motion.moves,
                 motion.seconds);
  }  // the camera goes first: no more frames asked of the robot
  robot.stop();
  if (!o.record_file.empty()) write_record(o.record_file, robot.commands());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"handeye-sim: simulated robot (Modbus/TCP) and camera (GigE Vision) on loopback"};
  Options o;
  add_link_options(app, o);
  add_error_options(app, o);
  add_config_options(app, o);
  CLI11_PARSE(app, argc, argv);
  std::signal(SIGUSR1, on_usr1);  // before anything can ask (the system tests send these)
  std::signal(SIGUSR2, on_usr2);
  if (o.camera_address.rfind("127.", 0) != 0) {
    std::cerr << "handeye-sim: --camera-address " << o.camera_address << ": must be a loopback address (127.x.y.z)\n";
    return 64;
  }
  try {
    return run_cell(o);
  } catch (const Failure& f) {
    std::cerr << "handeye-sim: " << f.message << "\n";
    return f.status;
  }
}
