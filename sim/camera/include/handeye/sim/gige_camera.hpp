// A simulated GigE Vision camera on loopback: Aravis's fake camera speaking the real protocol
// (GVCP control on UDP 3956, GVSP stream) on 127.0.0.1, serving frames of a fixed size that the
// owner sets (set_frame) or renders on demand (set_frame_source). Clients open it by address:
// open_gige_camera("127.0.0.1"). One instance per address at a time (the GVCP port is fixed).
// A frame's first packet leaves no sooner than its exposure time (ExposureTime) after the
// exposure began (the trigger), as with a real sensor.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "handeye/vision/image.hpp"

namespace handeye::sim {

class SimGigECamera {
 public:
  /// Called from the camera's thread before each frame; returns the frame to send (mono, the
  /// camera's size). Must not block for long.
  using FrameSource = std::function<vision::Image()>;

  /// Starts serving width x height Mono8 frames (max 2048 x 2048, the fake sensor) on
  /// `address`; the serial has at most 15 characters (std::invalid_argument otherwise). Throws
  /// std::runtime_error naming the address if the camera cannot start (e.g. the port is taken).
  SimGigECamera(int width_px, int height_px, const std::string& serial = "HANDEYE-SIM-0",
                const std::string& address = "127.0.0.1");
  ~SimGigECamera();
  SimGigECamera(const SimGigECamera&) = delete;
  SimGigECamera& operator=(const SimGigECamera&) = delete;

  /// The frame sent from now on (converted to mono; must be width x height, else
  /// std::invalid_argument).
  void set_frame(const vision::Image& frame);
  /// A callback producing each frame instead (replaces set_frame's frame; nullptr to stop).
  void set_frame_source(FrameSource source);

  /// From now on each GVSP packet (leader, payload or trailer) is dropped with probability
  /// `ratio`, as on a lossy link (Aravis's fake camera: property gvsp-lost-ratio; it never resends,
  /// so a frame that lost a packet reaches the client incomplete). Not seeded: which packets go is
  /// random. 0 (the default) sends everything; std::invalid_argument outside [0, 1].
  void set_packet_loss(double ratio);
  [[nodiscard]] double packet_loss() const;
  /// The GVSP packet size the client set up (bytes, headers included; 0 before a client streams).
  [[nodiscard]] std::uint32_t stream_packet_size() const;

  /// The camera goes off the network, as one that freezes or loses power: it answers no control
  /// packet and sends no frame until come_back(). Idempotent.
  void go_offline();
  /// Back on the network as after a power cycle: it knows no controller (a client that held it
  /// must take control again) and streams nothing until a client starts it. Idempotent. Throws
  /// std::runtime_error if the fake camera cannot start again.
  void come_back();
  /// go_offline() then come_back(): the camera restarts.
  void restart();
  [[nodiscard]] bool online() const;
  /// Whether a client holds the camera's control channel (the privilege register is set).
  [[nodiscard]] bool has_controller() const;
  /// Lets the controller go, as a camera does when it misses its controller's heartbeat (3 s
  /// here): streaming stops until a client takes control again.
  void drop_controller();

  [[nodiscard]] const std::string& address() const;
  [[nodiscard]] int width_px() const;
  [[nodiscard]] int height_px() const;
  /// Frames filled so far.
  [[nodiscard]] std::uint64_t frames_served() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::sim
