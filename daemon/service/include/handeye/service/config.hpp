// handeyed's configuration (TOML; every key is documented in docs/daemon.md).
//
// load_config() validates every key up front: an unknown key, a wrong type or a value outside its
// range is a ConfigError whose message names the key, the value and the rule, and handeyed exits
// with status 78 (EX_CONFIG) before touching the robot.
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>

#include "handeye/core/camera.hpp"
#include "handeye/core/plan.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/core/setup.hpp"
#include "handeye/io/export.hpp"
#include "handeye/robot/robot.hpp"
#include "handeye/vision/mask.hpp"

namespace handeye::service {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RobotConfig {
  std::string link = "modbus";   ///< "modbus" or "can"
  std::string preset = "generic";
  std::filesystem::path map_file;  ///< explicit register map (overrides preset)
  std::string host = "127.0.0.1";
  int port = 502;
  int unit_id = 1;
  std::string can_interface = "can0";
  /// Instead of SocketCAN: a Unix SOCK_SEQPACKET socket carrying struct can_frame packets
  /// (handeye-sim's CAN side).
  std::filesystem::path can_socket;
  std::chrono::milliseconds response_timeout{250};
  std::chrono::milliseconds poll_period{10};  ///< Modbus: status polling during a move
  /// CAN: no complete feedback cycle for this long and the pose is stale (reads fail, moves stop).
  std::chrono::milliseconds stale_after{100};
  std::optional<core::Pose> flange_T_tcp;  ///< controllers that report the TCP
  double pose_sigma_m = 0.0;    ///< reported flange position noise, per axis (repeatability, resolution)
  double pose_sigma_deg = 0.0;  ///< reported flange rotation noise
};

struct CameraConfig {
  std::string kind = "gige";  ///< "gige", "v4l2", "files"
  std::string address = "127.0.0.1";
  std::string device = "/dev/video0";
  std::filesystem::path directory;
  std::chrono::milliseconds grab_timeout{3000};
  int width_px = 0;
  int height_px = 0;
  double focal_length_px = 0.0;
  Eigen::Vector2d principal_point_px{0.0, 0.0};
  std::string trigger = "free_run";  ///< "free_run" or "software" (one frame per grab)
  std::optional<double> exposure_us;
  std::optional<double> gain_db;
  /// The camera watch (camera/watched_camera.hpp): idle check interval, reopen backoff.
  std::chrono::milliseconds watch_period{1000};
  std::chrono::milliseconds reopen_backoff{500};
  std::chrono::milliseconds reopen_backoff_max{8000};
};

struct ProcedureConfig {
  core::PlanOptions plan;
  bool force_plan_kind = false;  ///< plan = "translations" or "tilted" (not "auto")
  double speed_m_s = 0.05;
  std::chrono::milliseconds settle{150};
  std::chrono::milliseconds move_timeout{20000};
  int min_views = 6;
  int max_frameless_views = 3;  ///< views in a row without a frame before the calibration stops
  double target_rotation_deg = 0.0;
  double target_translation_m = 0.0;
  double max_reprojection_rms_px = 3.0;
  double max_leave_one_out_sigma = 3.0;
  /// procedure.flange_T_camera_guess (procedure.base_T_camera_guess in eye_to_hand): the camera
  /// mount's guess, for planning with the mask not taught.
  core::Pose flange_T_camera_guess = core::Pose::Identity();
  /// The translation components of what the flange carries, held at these values where the views
  /// cannot determine them (limits.rotation "none" or "about_z" with the mask not taught;
  /// core/calibrate.hpp given_flange_translation_m): flange_T_camera's in eye_in_hand
  /// (procedure.flange_t_camera_x_m, _y_m, _z_m), flange_T_mask's in eye_to_hand
  /// (procedure.flange_t_mask_x_m, _y_m, _z_m).
  std::array<std::optional<double>, 3> given_flange_translation_m;
};

/// A check of the stored result (verify, docs/daemon.md "The check"): its defaults and thresholds.
struct VerifyConfig {
  int views = 4;                     ///< views a check takes when the request names none (1-20)
  double min_separation_m = 0.01;    ///< each apart from every recorded view by this in flange position ...
  double min_separation_deg = 3.0;   ///< ... or this in orientation
  double false_alarm_rate = 1e-3;    ///< how often an unchanged cell is called drifted
};

struct LimitsConfig {
  core::PlanLimits plan;
  double max_speed_m_s = 0.25;
  double jog_max_step_m = 0.05;
  double jog_max_step_deg = 10.0;
};

struct ControlConfig {
  std::filesystem::path socket = "/run/handeye/control.sock";
  std::string group;          ///< may move the robot besides root; empty: root only
  unsigned mode = 0660;
  int max_clients = 8;        ///< per listener and per class of peer (may move / may not)
  std::size_t max_request_bytes = 65536;
  /// A Unix peer that may not move the robot, with no request in progress (a watch is one), is
  /// disconnected after this long without a request; 0: never.
  std::chrono::milliseconds idle_timeout{60000};
  /// TCP: a connection not authenticated this long after it was accepted is closed.
  std::chrono::milliseconds auth_timeout{10000};
  std::size_t max_output_bytes = 4u << 20;  ///< answers queued unread for one client: past it, it is disconnected
  int max_queued_requests = 16;              ///< one client's requests waiting for the worker
  /// Log lines a peer can cause, per 10 s window: per source (a uid, a TCP address) and in all.
  int log_lines_per_source = 5;
  int log_lines_total = 50;
  /// The optional TCP listener: 0 = none (the default). Its peers authenticate with the token.
  int tcp_port = 0;
  std::string tcp_address = "127.0.0.1";  ///< a numeric IPv4 or IPv6 address
  bool tcp_allow_remote = false;          ///< without it only loopback addresses are accepted
  std::filesystem::path token_file;       ///< required with tcp_port
  std::string token;                      ///< read from token_file by load_config (never logged)
};

/// Bounds of the state directory's exports/ (export requests, grab overlays).
struct ExportLimits {
  int max_files_per_peer = 32;                   ///< files one peer wrote that are still there
  std::int64_t max_bytes_per_peer = 64ll << 20;  ///< their bytes
  std::int64_t max_bytes = 256ll << 20;          ///< exports/ as a whole, whoever wrote it
};

struct Config {
  /// Top-level `setup`: camera on the flange ("eye_in_hand", the default) or fixed in the cell
  /// looking at a mask the flange carries ("eye_to_hand").
  core::Setup setup = core::Setup::kEyeInHand;
  RobotConfig robot;
  CameraConfig camera;
  vision::MaskSpec mask;
  /// The taught mask mount: mask.base_T_mask, or mask.flange_T_mask in eye_to_hand; absent: estimated.
  std::optional<core::Pose> base_T_mask;
  ProcedureConfig procedure;
  VerifyConfig verify;
  LimitsConfig limits;
  std::filesystem::path state_dir = "/var/lib/handeye";
  std::filesystem::path presets_dir;  ///< where preset NAME.toml files live
  ExportLimits exports;
  ControlConfig control;
  io::ExportFrames export_frames;  ///< [export] *_frame: frame names in the ROS, URDF and OpenCV files
  std::string log_level = "info";
  std::filesystem::path file;  ///< the file read
};

/// Parses and validates; `file` names the source in messages and resolves relative paths.
Config parse_config(const std::string& toml_text, const std::filesystem::path& file);
/// Reads and parses a file, then checks what the paths name (check_paths) and reads
/// control.token_file (load_token); throws ConfigError (also when a file cannot be read).
Config load_config(const std::filesystem::path& file);

/// Checks the speeds of the configuration against the robot link's speed step (the register map's
/// speed register, PiPER's 1 %): procedure.speed_m_s (the calibration's and the jog's default) and
/// limits.max_speed_m_s must not be below it, or the controller would be sent 0. Throws ConfigError
/// naming the key, the value, the step and what sets it.
void check_speed_resolution(const Config& config, const robot::SpeedResolution& resolution);

/// What the configured paths name on this machine: control.socket must not be an existing file
/// other than a socket (handeyed never removes one), storage.state_dir must be a directory if it
/// exists; otherwise a ConfigError naming the key and the path.
void check_paths(const Config& config);

/// Reads the TCP token into config.control.token when control.tcp_port is set. The file must be a
/// regular file with no permission for group or others, holding one line of 16 to 100 printable
/// characters (a trailing newline is ignored); otherwise a ConfigError naming the file.
void load_token(Config& config);

/// True for 127.0.0.0/8, ::1 and ::ffff:127.0.0.0/104; false for anything else, including text
/// that is not a numeric address.
bool is_loopback_address(const std::string& address);

}  // namespace handeye::service
