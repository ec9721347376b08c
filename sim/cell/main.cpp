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
}  // namespace

int main(int argc, char** argv) {
  using namespace handeye;
  CLI::App app{"handeye-sim: simulated robot (Modbus/TCP) and camera (GigE Vision) on loopback"};
  int port = 1502;
  std::string preset_file;
  std::string camera_address = "127.0.0.1";
  std::string truth_file;
  double lifetime_s = 600;
  double noise_grey = 2.0;
  double pose_noise_m = 1e-5, pose_noise_deg = 0.001;
  std::string daemon_config;
  std::string state_dir = "state";
  bool unknown_mask = false;
  unsigned long long seed = 1;
  app.add_option("--port", port, "Modbus/TCP port on 127.0.0.1 (0: pick one)")->check(CLI::Range(0, 65535));
  app.add_option("--map", preset_file, "Register map (TOML preset file; --link modbus)");
  std::string link = "modbus";
  std::string can_socket = "can.sock";
  app.add_option("--link", link, "Robot link: modbus (Modbus/TCP) or can (PiPER CAN frames on --can-socket)")
      ->check(CLI::IsMember({"modbus", "can"}));
  app.add_option("--can-socket", can_socket, "Unix SOCK_SEQPACKET socket path of the CAN link");
  app.add_option("--camera-address", camera_address, "Loopback address of the GigE camera (127.x.y.z)");
  app.add_option("--truth", truth_file, "Write the ground truth here (handeye-truth/1)");
  app.add_option("--lifetime", lifetime_s, "Stop by itself after this many seconds")->check(CLI::Range(1.0, 86400.0));
  app.add_option("--noise-grey", noise_grey, "Sensor noise (grey levels)")->check(CLI::NonNegativeNumber);
  app.add_option("--pose-noise-m", pose_noise_m, "Reported flange position noise (m, per axis)")->check(CLI::NonNegativeNumber);
  app.add_option("--pose-noise-deg", pose_noise_deg, "Reported flange rotation noise (deg)")->check(CLI::NonNegativeNumber);
  double arm_repeatability_m = 0.0, arm_repeatability_deg = 0.0, joint_offset_sigma_deg = 0.0;
  app.add_option("--pose-error-m", arm_repeatability_m,
                 "The arm's repeatability: each move comes to rest off by this much per axis (m, sigma); not declared in "
                 "--daemon-config")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--pose-error-deg", arm_repeatability_deg,
                 "The arm's orientation repeatability per move (deg, sigma per axis); not declared in --daemon-config")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--joint-offset-deg", joint_offset_sigma_deg,
                 "Kinematic error: encoder zero offsets of a six-axis arm drawn with this sigma (deg) from --seed; the "
                 "controller reports its nominal model's pose; not declared in --daemon-config")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", seed, "Random seed");
  app.add_option("--daemon-config", daemon_config, "Write a handeyed configuration for this cell here");
  app.add_option("--state-dir", state_dir, "state_dir of that configuration");
  app.add_flag("--unknown-mask", unknown_mask, "In that configuration, leave base_T_mask out (tilted plan)");
  int views = 0;
  app.add_option("--views", views, "In that configuration, procedure.views (default 18, 24 with --unknown-mask)")->check(CLI::Range(3, 200));
  double packet_loss = 0.0;
  app.add_option("--packet-loss", packet_loss, "Drop each GigE Vision stream packet with this probability (the camera never resends)")
      ->check(CLI::Range(0.0, 1.0));
  bool render_on_trigger = false;
  app.add_flag("--render-on-trigger", render_on_trigger,
               "Render each frame when it is triggered, never ahead while the arm rests (a frame then costs a render)");
  std::vector<double> knock;
  app.add_option("--knock", knock,
                 "The camera mount knocked: the true flange_T_camera moved by rx ry rz (deg, about the flange axes) and tx ty tz (mm) "
                 "from the cell's (the written configuration and the truth file say where it now is)")
      ->expected(6);
  std::string record_file;
  app.add_option("--record", record_file, "At exit, write every command the robot received here (JSON)");
  CLI11_PARSE(app, argc, argv);
  std::signal(SIGUSR1, on_usr1);  // before anything can ask (the system tests send these)
  std::signal(SIGUSR2, on_usr2);
  if (camera_address.rfind("127.", 0) != 0) {
    std::cerr << "handeye-sim: --camera-address " << camera_address << ": must be a loopback address (127.x.y.z)\n";
    return 64;
  }

  // The cell: mask on the table, camera on the flange looking down at it from 0.35 m.
  const core::Pose mounted = core::make_pose(
      core::euler_to_matrix(Eigen::Vector3d(91.0, 2.0, -1.5) * M_PI / 180, core::kIntrinsicZYX), {0.035, -0.02, 0.075});
  Eigen::Matrix<double, 6, 1> knock_delta = Eigen::Matrix<double, 6, 1>::Zero();
  for (std::size_t i = 0; i < knock.size(); ++i) knock_delta[static_cast<Eigen::Index>(i)] = i < 3 ? knock[i] * M_PI / 180 : knock[i] * 1e-3;
  // The true mount; the cell's start pose and the configuration's guess stay those of the mount
  // before the knock (the robot is where it was, the camera is not).
  const core::Pose flange_T_camera = core::perturb_left(mounted, knock_delta);
  const core::Pose base_T_mask =
      core::make_pose(core::axis_rotation(core::Axis::kX, M_PI) * core::axis_rotation(core::Axis::kZ, 0.2), {0.5, 0.05, 0.0});
  const Eigen::Vector3d centre = base_T_mask * Eigen::Vector3d(0.08, 0.06, 0);
  const core::Pose start_camera = core::make_pose(base_T_mask.linear(), centre - 0.35 * base_T_mask.linear().col(2));
  sim::RenderSettings rs = sim::cell_render_settings();
  rs.noise_sigma_grey = noise_grey;
  rs.seed = seed;

  const bool can_link = link == "can";
  sim::SimRobotConfig sc;
  if (!can_link) {
    if (preset_file.empty()) {
      std::cerr << "handeye-sim: --map: required with --link modbus\n";
      return 64;
    }
    try {
      sc.map = modbus::load_register_map(preset_file);
    } catch (const std::exception& e) {
      std::cerr << "handeye-sim: --map: " << e.what() << "\n";
      return 66;
    }
  }
  sc.port = port;
  sc.initial_base_T_flange = start_camera * mounted.inverse();
  sc.noise_translation_m = pose_noise_m;
  sc.noise_rotation_rad = pose_noise_deg * M_PI / 180;
  sc.max_accel_m_s2 = 2.0;
  sc.seed = seed;
  sc.arm_error.repeatability_m = arm_repeatability_m;
  sc.arm_error.repeatability_deg = arm_repeatability_deg;
  sc.arm_error.joint_offset_deg = sim::ArmError::draw_joint_offsets_deg(joint_offset_sigma_deg, seed);
  sc.arm_error.seed = seed;
  if (sim::ArmError(sc.arm_error).enabled()) {
    const auto& o = sc.arm_error.joint_offset_deg;
    spdlog::info("robot: undeclared arm error: repeatability {} m / {} deg per move, joint offsets [{:.4f}, {:.4f}, {:.4f}, "
                 "{:.4f}, {:.4f}, {:.4f}] deg",
                 arm_repeatability_m, arm_repeatability_deg, o[0], o[1], o[2], o[3], o[4], o[5]);
  }
  sc.max_lifetime = std::chrono::milliseconds(static_cast<long long>(lifetime_s * 1000));
  // One robot or the other; the camera and the record ask whichever runs.
  std::unique_ptr<sim::SimRobot> modbus_robot;
  std::unique_ptr<sim::SimCanServer> can_robot;
  int bound = 0;
  if (can_link) {
    sim::SimCanConfig cc;
    cc.initial_base_T_flange = sc.initial_base_T_flange;
    cc.noise_translation_m = sc.noise_translation_m;
    cc.noise_rotation_rad = sc.noise_rotation_rad;
    cc.arm_error = sc.arm_error;
    cc.max_accel_m_s2 = sc.max_accel_m_s2;
    cc.seed = seed;
    cc.max_lifetime = sc.max_lifetime;
    try {
      can_robot = std::make_unique<sim::SimCanServer>(cc, can_socket);
    } catch (const std::exception& e) {
      std::cerr << "handeye-sim: --can-socket: " << e.what() << "\n";
      return 71;
    }
    can_robot->start();
  } else {
    modbus_robot = std::make_unique<sim::SimRobot>(sc);
    bound = modbus_robot->start();
  }
  auto true_base_T_flange = [&] { return can_link ? can_robot->true_base_T_flange() : modbus_robot->true_base_T_flange(); };

  std::unique_ptr<sim::StillSceneFrames> frames;  // declared first, destroyed after the camera that asks it
  std::unique_ptr<sim::SimGigECamera> camera;
  try {
    camera = std::make_unique<sim::SimGigECamera>(rs.width_px, rs.height_px, "HANDEYE-SIM-0", camera_address);
  } catch (const std::exception& e) {
    std::cerr << "handeye-sim: camera: " << e.what() << "\n";
    return 69;
  }
  camera->set_packet_loss(packet_loss);
  // Each frame shows the mask from the flange's true pose when the frame is taken. While the arm
  // rests (or settles towards where it will rest) that image is rendered ahead, so that a frame
  // costs about what a real camera's does (exposure and transfer) instead of a render.
  auto camera_T_mask_at = [&](const core::Pose& base_T_flange) {
    return (base_T_flange * flange_T_camera).inverse() * base_T_mask;
  };
  if (!render_on_trigger) {
    frames = std::make_unique<sim::StillSceneFrames>(
        [&] { return camera_T_mask_at(true_base_T_flange()); },
        [&]() -> std::optional<core::Pose> {
          const auto rest = can_link ? can_robot->resting_base_T_flange() : modbus_robot->resting_base_T_flange();
          if (!rest) return std::nullopt;
          return camera_T_mask_at(*rest);
        },
        [&](const core::Pose& camera_T_mask, std::uint64_t frame_seed) {
          sim::RenderSettings s = rs;
          s.seed = frame_seed;
          return sim::render_mask(s, camera_T_mask).image;
        },
        seed);
    camera->set_frame_source([&] { return frames->frame(); });
  } else {
    camera->set_frame_source([&, frame_seed = seed]() mutable {
      sim::RenderSettings s = rs;
      s.seed = frame_seed++;
      return sim::render_mask(s, camera_T_mask_at(true_base_T_flange())).image;
    });
  }

  if (!truth_file.empty()) {
    io::Truth t;
    t.flange_T_camera = flange_T_camera;
    t.base_T_mask = base_T_mask;
    t.camera.focal_length_px = 1000.0;
    t.camera.principal_point_px = {511.5, 383.5};
    io::write_file_atomic(truth_file, io::truth_to_json(t));
  }
  if (!daemon_config.empty()) {
    auto vec = [](const Eigen::VectorXd& v) {
      std::ostringstream o;
      o.precision(17);
      o << "[";
      for (int i = 0; i < v.size(); ++i) o << (i ? ", " : "") << v[i];
      o << "]";
      return o.str();
    };
    auto pose = [&](const core::Pose& p) {
      return "{ translation_m = " + vec(p.translation()) + ", quaternion_xyzw = " +
             vec(core::matrix_to_quaternion_xyzw(p.linear())) + " }";
    };
    const Eigen::Vector3d st = sc.initial_base_T_flange.translation();
    // The mounting guess a drawing would give: 4 mm and 2 degrees off the truth.
    const core::Pose guess =
        core::perturb_left(mounted, (Eigen::Matrix<double, 6, 1>() << 0.0, 0.02, 0.025, 0.004, -0.003, 0.0).finished());
    std::ostringstream c;
    c << "# handeyed configuration for the simulated cell (written by handeye-sim)\n";
    if (can_link) {
      c << "[robot]\nlink = \"can\"\ncan_socket = \"" << std::filesystem::absolute(can_socket).string()
        << "\"\n# the simulator's reported-pose noise plus PiPER's resolution (0.001 mm, 0.001 deg)\npose_sigma_m = "
        << std::sqrt(pose_noise_m * pose_noise_m + 1e-12 / 12)
        << "\npose_sigma_deg = " << std::sqrt(pose_noise_deg * pose_noise_deg + 1e-6 / 12) << "\n\n";
    } else {
      c << "[robot]\nlink = \"modbus\"\nmap = \"" << std::filesystem::absolute(preset_file).string() << "\"\nhost = \"127.0.0.1\"\nport = " << bound
        << "\n# the simulator's reported-pose noise plus the generic map's resolution (1e-6 m, 1e-6 rad)\npose_sigma_m = " << std::sqrt(pose_noise_m * pose_noise_m + 1e-12 / 12)
        << "\npose_sigma_deg = " << std::sqrt(pose_noise_deg * pose_noise_deg + std::pow(1e-6 * 180 / M_PI, 2) / 12) << "\n\n";
    }
    c
      << "[camera]\nkind = \"gige\"\naddress = \"" << camera_address << "\"\ntrigger = \"software\"\nwidth_px = " << rs.width_px << "\nheight_px = " << rs.height_px
      << "\nfocal_length_px = 980.0  # the lens's nominal value; the calibration estimates it\nprincipal_point_px = [511.5, 383.5]\n\n"
      << "[mask]\ntype = \"modified_circle_grid\"\nrows = 7\ncols = 9\npitch_m = 0.02\ndot_diameter_m = 0.008\norigin_dot_diameter_m = 0.013\n";
    if (!unknown_mask) c << "base_T_mask = " << pose(base_T_mask) << "\n";
    c << "\n[procedure]\nviews = " << (views > 0 ? views : unknown_mask ? 24 : 18) << "\ntranslation_m = 0.07\ntilt_deg = 25\nspeed_m_s = 0.2\nsettle_ms = 100\nmin_views = " << (views > 0 ? std::min(6, views) : 6) << "\n"
      << "flange_T_camera_guess = " << pose(guess) << "\n\n"
      << "[limits]\nworkspace_min_m = " << vec(st - Eigen::Vector3d(0.35, 0.35, 0.35)) << "\nworkspace_max_m = "
      << vec(st + Eigen::Vector3d(0.35, 0.35, 0.35)) << "\nmax_distance_from_start_m = 0.3\nmax_rotation_from_start_deg = 40\nmax_speed_m_s = 0.25\n\n"
      << "[storage]\nstate_dir = \"" << state_dir << "\"\n\n[control]\nsocket = \"control.sock\"\n";
    io::write_file_atomic(daemon_config, c.str());
  }
  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);
  if (can_link) {
    std::cout << "handeye-sim: robot CAN (PiPER frames) on " << can_socket << ", GigE camera on " << camera_address;
  } else {
    std::cout << "handeye-sim: robot Modbus/TCP on 127.0.0.1:" << bound << ", GigE camera on " << camera_address;
  }
  if (packet_loss > 0) std::cout << " (dropping " << packet_loss << " of its stream packets)";
  std::cout << std::endl;
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<long long>(lifetime_s * 1000));
  while (!g_stop && std::chrono::steady_clock::now() < until && (can_link || modbus_robot->running())) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    try {
      apply_camera_faults(*camera);
    } catch (const std::exception& e) {
      std::cerr << "handeye-sim: camera: " << e.what() << std::endl;
    }
  }
  if (frames) {
    const auto st = frames->stats();
    spdlog::info("camera frames: {} from images prepared while the arm rested, {} rendered when asked, {} prepared and discarded",
                 st.handed_prepared, st.rendered_on_demand, st.discarded);
  }
  const sim::MotionTotals motion = can_link ? can_robot->completed_motion() : modbus_robot->completed_motion();
  spdlog::info("robot: {} moves completed in {:.3f} s of motion (command received to in position and settled)", motion.moves,
               motion.seconds);
  camera.reset();  // no more frames asked for
  frames.reset();
  if (can_link) {
    can_robot->stop();
  } else {
    modbus_robot->stop();
  }
  if (!record_file.empty()) {
    std::ostringstream o;
    o.precision(17);
    o << "{\"format\": \"handeye-sim-commands/1\", \"commands\": [";
    bool first = true;
    for (const auto& c : can_link ? can_robot->commands() : modbus_robot->commands()) {
      const char* kind = c.kind == sim::CommandRecord::Kind::kMove ? "move" : c.kind == sim::CommandRecord::Kind::kStop ? "stop" : "unknown";
      const Eigen::Vector3d t = c.base_T_flange.translation();
      const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(c.base_T_flange.linear());
      o << (first ? "" : ",") << "\n {\"kind\": \"" << kind << "\", \"speed_m_s\": " << c.speed_m_s << ", \"translation_m\": [" << t.x()
        << ", " << t.y() << ", " << t.z() << "], \"quaternion_xyzw\": [" << q[0] << ", " << q[1] << ", " << q[2] << ", " << q[3] << "]}";
      first = false;
    }
    o << "\n]}\n";
    io::write_file_atomic(record_file, o.str());
  }
  return 0;
}
