// The handshake of the Modbus robot driver: command and acknowledge sequencing and the motion
// protocol on top of the transport (transport.hpp) and the register image (register_image.hpp).
//
// The protocol (register_map.hpp): the driver writes the move's values, then the command register
// (move or stop), then increments the request counter if the map has one; the controller echoes
// the counter in its acknowledge register once it has taken the command, and reports progress in
// its status register. Idle, the status is polled every status_period; during a move every
// poll_period, until the move ends.
//
// Contract (all calls on the driver's thread):
// - At most one move at a time; a second one is kBusy. Every move ends exactly once, with its
//   callback: done, aborted (stopped on request, or by the controller), refused, fault, e-stop,
//   stale heartbeat or undecodable status (a stop is sent), kTimeout after its timeout (a stop is
//   sent), link lost, or driver shut down.
// - A status only counts once the command is acknowledged (with an ack register); without one,
//   "done" counts only after "moving" was seen or start_grace has passed.
// - A stop that cannot be sent (the link is down or the write failed) is owed: it is the first
//   command sent once it can be, and no move is sent while it is owed.
// - The request counter continues the controller's on every new connection.
#pragma once

#include <functional>
#include <optional>
#include <string>

#include "handeye/modbus/modbus_robot.hpp"
#include "register_image.hpp"
#include "transport.hpp"

namespace handeye::modbus::detail {

class Handshake {
 public:
  /// Runs a callback for the caller (through the configured dispatcher).
  using Deliver = std::function<void(std::function<void()>)>;

  /// Everything referenced must outlive the handshake.
  Handshake(const ModbusRobotConfig& cfg, const robot::ToolOffset& tool, Transport& transport,
            LinkBoard& link, Heartbeat& heartbeat, Deliver deliver);

  /// After the transport connected: continues the request counter and sends an owed stop.
  void on_connected();
  /// The link dropped: a move in progress fails with kNotConnected and leaves a stop owed.
  void on_link_lost(const std::string& why);

  /// Sends a move (values, then command); its callback runs when it ends.
  void start_move(const robot::MoveRequest& request, robot::MoveCallback done);
  /// Sends a stop; the callback runs once it is written (or failed, the stop then owed).
  void stop(robot::StopCallback done);
  /// Records a stop to send before any other command.
  void owe_stop(const std::string& why);
  /// Sends the owed stop, if any; false while it is still owed.
  bool deliver_owed_stop();

  /// When the next status poll is due.
  [[nodiscard]] robot::Clock::time_point next_poll() const { return move_ ? next_move_poll_ : next_status_; }
  /// Runs the status poll that is due, if any (the move's, else the idle one).
  void poll_due();
  /// Leaving: sends a stop for a move in progress and ends it with kShutdown.
  void shut_down();

 private:
  struct ActiveMove {
    robot::MoveRequest request;
    robot::MoveCallback cb;
    robot::Clock::time_point started;
    robot::Clock::time_point deadline;
    std::optional<int> expected_ack;
    bool seen_moving = false;
    bool stop_sent = false;
    std::string last_status = "none";
  };

  Io send_command(int code, robot::Error& err);
  void send_stop(const std::string& why);
  std::optional<robot::Error> read_status(StatusReading& s);
  void poll_status();
  void poll_move();
  bool end_on_status(const StatusReading& s, robot::Clock::time_point now);
  void end_on_timeout(bool acknowledged);
  void finish_move(const robot::Error& e);

  const ModbusRobotConfig& cfg_;
  const robot::ToolOffset& tool_;
  Transport& transport_;
  LinkBoard& link_;
  Heartbeat& heartbeat_;
  Deliver deliver_;
  std::vector<Block> status_plan_;

  std::optional<ActiveMove> move_;
  robot::Clock::time_point next_move_poll_, next_status_;
  int request_counter_ = 0;
  bool stop_owed_ = false;
  std::string stop_owed_why_;
};

}  // namespace handeye::modbus::detail
