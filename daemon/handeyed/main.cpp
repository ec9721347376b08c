// handeyed: the calibration service the cell PC runs (docs/daemon.md).
#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <iostream>

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <system_error>

#include "handeye/camera/camera.hpp"
#include "handeye/camera/watched_camera.hpp"
#include "handeye/can/can_bus.hpp"
#include "handeye/can/can_robot.hpp"
#include "handeye/modbus/modbus_robot.hpp"
#include "handeye/modbus/register_map.hpp"
#include "handeye/service/config.hpp"
#include "handeye/service/server.hpp"
#include "handeye/service/service.hpp"
#include "source_presets.hpp"

namespace {

constexpr int kExitConfig = 78;

constexpr int kExitUnavailable = 69;  // EX_UNAVAILABLE: systemd restarts us

constexpr int kExitCantCreate = 73;  // EX_CANTCREAT: the state directory cannot be used; the unit does not restart

std::filesystem::path presets_dir(const handeye::service::Config& c) {
  if (!c.presets_dir.empty()) return c.presets_dir;
  std::error_code ec;
  // Installed: PREFIX/sbin/handeyed and PREFIX/share/handeye/presets.
  const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const auto installed = exe.parent_path().parent_path() / "share" / "handeye" / "presets";
    if (std::filesystem::is_directory(installed, ec)) return installed;
  }
  return handeyed::source_presets_dir();
}

/// The link is not there (no such interface, nothing listening): not a configuration error.
class LinkUnavailable : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// robot.can_socket: a Unix SOCK_SEQPACKET socket carrying one struct can_frame per packet (the
/// simulator's CAN seam); otherwise SocketCAN on robot.can_interface.
std::unique_ptr<handeye::can::CanBus> open_can_bus(const handeye::service::Config& c) {
  using namespace handeye;
  if (c.robot.can_socket.empty()) {
    try {
      return can::CanBus::open_socketcan(c.robot.can_interface);
    } catch (const std::system_error& e) {
      throw LinkUnavailable(std::string("robot.can_interface: ") + e.what());
    }
  }
  const std::string path = c.robot.can_socket.string();
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  const int fd = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
  if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const int e = errno;
    if (fd >= 0) ::close(fd);
    throw LinkUnavailable("robot.can_socket " + path + ": connect: " + std::strerror(e));
  }
  return can::CanBus::adopt_fd(fd, "unix:" + path);
}

std::unique_ptr<handeye::robot::Robot> make_can_robot(const handeye::service::Config& c) {
  using namespace handeye;
  can::CanRobotConfig rc;
  rc.limits.workspace_min_m = c.limits.plan.workspace_min_m;
  rc.limits.workspace_max_m = c.limits.plan.workspace_max_m;
  rc.limits.max_speed_m_s = c.limits.max_speed_m_s;
  if (c.robot.flange_T_tcp) rc.flange_T_tcp = *c.robot.flange_T_tcp;
  rc.stale_after = c.robot.stale_after;
  auto bus = open_can_bus(c);
  spdlog::info("robot: CAN (PiPER frames) on {}", bus->name());
  return std::make_unique<can::CanRobot>(rc, std::move(bus));
}

std::filesystem::path map_file(const handeye::service::Config& c) {
  return c.robot.map_file.empty() ? presets_dir(c) / (c.robot.preset + ".toml") : c.robot.map_file;
}

handeye::modbus::RegisterMap load_map(const handeye::service::Config& c) {
  try {
    return handeye::modbus::load_register_map(map_file(c).string());
  } catch (const std::exception& e) {
    throw handeye::service::ConfigError(c.file.string() + ": robot.preset / robot.map: " + e.what());
  }
}

/// The robot link's speed step, from the configuration alone (the Modbus map is loaded).
handeye::robot::SpeedResolution link_speed_resolution(const handeye::service::Config& c) {
  if (c.robot.link == "can") return handeye::can::speed_resolution(handeye::can::PiperPreset{});
  return handeye::modbus::speed_resolution(load_map(c));
}

std::unique_ptr<handeye::robot::Robot> make_robot(const handeye::service::Config& c) {
  using namespace handeye;
  if (c.robot.link == "can") return make_can_robot(c);
  modbus::ModbusRobotConfig rc;
  rc.map = load_map(c);
  rc.host = c.robot.host;
  rc.port = c.robot.port;
  rc.unit_id = c.robot.unit_id;
  rc.response_timeout = c.robot.response_timeout;
  rc.poll_period = c.robot.poll_period;
  rc.limits.workspace_min_m = c.limits.plan.workspace_min_m;
  rc.limits.workspace_max_m = c.limits.plan.workspace_max_m;
  rc.limits.max_speed_m_s = c.limits.max_speed_m_s;
  if (c.robot.flange_T_tcp) rc.flange_T_tcp = *c.robot.flange_T_tcp;
  try {
    modbus::validate(rc);
  } catch (const std::invalid_argument& e) {
    throw service::ConfigError(c.file.string() + ": robot: " + e.what());
  }
  spdlog::info("robot: Modbus/TCP {}:{} unit {}, register map {}", rc.host, rc.port, rc.unit_id, map_file(c).string());
  return std::make_unique<modbus::ModbusRobot>(rc);
}

/// Opens the camera and applies camera.exposure_us, gain_db and trigger. A setting the camera
/// does not have is a configuration error (78: restarting would not help). Also the camera
/// watch's opener: a camera reopened after a loss is set up and proven the same way.
std::unique_ptr<handeye::camera::Camera> open_camera(const handeye::service::Config& c) {
  using namespace handeye;
  std::unique_ptr<camera::Camera> cam;
  if (c.camera.kind == "gige") {
    cam = camera::open_gige_camera(c.camera.address);
  } else if (c.camera.kind == "v4l2") {
    cam = camera::open_v4l2_camera(c.camera.device, {c.camera.width_px, c.camera.height_px, 4});
  } else {
    cam = camera::open_file_camera(c.camera.directory, {true});
  }
  auto refuse = [&](const std::string& key, const std::string& what) {
    throw service::ConfigError(c.file.string() + ": camera." + key + ": " + cam->device() + " " + what);
  };
  if (c.camera.exposure_us) {
    if (!cam->has_exposure()) refuse("exposure_us", "has no exposure control");
    cam->set_exposure_us(*c.camera.exposure_us);
  }
  if (c.camera.gain_db) {
    if (!cam->has_gain()) refuse("gain_db", "has no gain control");
    cam->set_gain_db(*c.camera.gain_db);
  }
  if (c.camera.trigger == "software") {
    if (!cam->has_trigger()) refuse("trigger", "has no software trigger");
    cam->set_trigger(camera::TriggerMode::kSoftware);
  }
  if (c.camera.kind == "gige") {
    // The stream is proven before READY: a camera that answers control packets but whose frames
    // never arrive (the stream port filtered, a packet size the path cannot carry) fails here,
    // by name, rather than at the first calibration. It also starts the camera's stream clock.
    const auto began = std::chrono::steady_clock::now();
    try {
      (void)cam->grab(camera::system_now_ns(), c.camera.grab_timeout);
    } catch (const camera::CameraError& e) {
      throw camera::CameraError(std::string("no frame arrives at start (is the GVSP stream port filtered?): ") + e.what());
    }
    spdlog::info("camera: first frame in {:.0f} ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - began).count());
  }
  spdlog::info("camera: {} ({} trigger)", cam->device(), c.camera.trigger);
  return cam;
}

/// The configured camera, watched: its state in status, reopened with backoff when it is lost.
std::unique_ptr<handeye::camera::Camera> make_camera(const handeye::service::Config& c) {
  using namespace handeye;
  auto first = open_camera(c);
  const std::string name = first->device();
  const camera::CameraWatchOptions watch{c.camera.watch_period, c.camera.reopen_backoff, c.camera.reopen_backoff_max, 2};
  return std::make_unique<camera::WatchedCamera>(name, [c] { return open_camera(c); }, std::move(first), watch);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"handeyed: camera-to-flange calibration service"};
  std::string config_file = "/etc/handeye/handeyed.toml";
  bool check_only = false;
  app.add_option("-c,--config", config_file, "Configuration file (TOML)");
  app.add_flag("--check-config", check_only, "Validate the configuration and exit (0 valid, 78 invalid)");
  CLI11_PARSE(app, argc, argv);

  auto logger = spdlog::stderr_color_mt("handeyed");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("%^%l%$ %v");  // journald adds the time

  handeye::service::Config config;
  try {
    config = handeye::service::load_config(config_file);
  } catch (const handeye::service::ConfigError& e) {
    std::cerr << "handeyed: invalid configuration: " << e.what() << "\n";
    return kExitConfig;
  }
  spdlog::set_level(spdlog::level::from_str(config.log_level));
  // The speeds against the link's step. --check-config on a machine without the register map (the
  // installed presets checked from a build tree) says it could not check them; a map that exists but
  // is broken is an error wherever it is checked, and at start a missing map is one too.
  std::string not_checked;
  try {
    std::error_code ec;
    if (check_only && config.robot.link != "can" && !std::filesystem::exists(map_file(config), ec)) {
      not_checked = " (register map " + map_file(config).string() + " not found here: the speeds were not checked against it)";
    } else {
      handeye::service::check_speed_resolution(config, link_speed_resolution(config));
    }
  } catch (const handeye::service::ConfigError& e) {
    std::cerr << "handeyed: invalid configuration: " << e.what() << "\n";
    return kExitConfig;
  }
  if (check_only) {
    std::cout << "handeyed: " << config_file << ": valid" << not_checked << "\n";
    return 0;
  }
  std::unique_ptr<handeye::robot::Robot> robot;
  std::unique_ptr<handeye::camera::Camera> camera;
  try {
    robot = make_robot(config);
  } catch (const handeye::service::ConfigError& e) {
    std::cerr << "handeyed: invalid configuration: " << e.what() << "\n";
    return kExitConfig;
  } catch (const LinkUnavailable& e) {
    spdlog::critical("robot link: {}", e.what());
    return kExitUnavailable;
  }
  try {
    camera = make_camera(config);
  } catch (const handeye::service::ConfigError& e) {
    std::cerr << "handeyed: invalid configuration: " << e.what() << "\n";
    return kExitConfig;
  } catch (const std::exception& e) {
    spdlog::critical("camera: {}", e.what());
    return kExitUnavailable;
  }
  robot->start();
  try {
    handeye::service::Service service(config, std::move(robot), std::move(camera), handeye::procedure::vision_detector(handeye::core::CameraModel{config.camera.focal_length_px, config.camera.principal_point_px, std::nullopt, 1.0, 0.0, 0.0}));
    return handeye::service::run_daemon(service);
  } catch (const handeye::service::StateDirError& e) {
    spdlog::critical("{}", e.what());
    return kExitCantCreate;
  } catch (const std::exception& e) {
    spdlog::critical("{}", e.what());
    return 70;
  }
}
