#include "handshake.hpp"

#include <spdlog/spdlog.h>

#include <sstream>

namespace handeye::modbus::detail {

using robot::Clock;
using robot::Error;
using robot::ErrorCode;
using robot::LinkState;
using std::chrono::milliseconds;

Handshake::Handshake(const ModbusRobotConfig& cfg, const robot::ToolOffset& tool, Transport& transport,
                     LinkBoard& link, Heartbeat& heartbeat, Deliver deliver)
    : cfg_(cfg),
      tool_(tool),
      transport_(transport),
      link_(link),
      heartbeat_(heartbeat),
      deliver_(std::move(deliver)),
      status_plan_(plan_reads(status_registers(cfg.map))) {}

void Handshake::on_connected() {
  // Continue the controller's request counter rather than restarting it.
  if (cfg_.map.request) {
    Error e;
    const Block b{Table::kHolding, cfg_.map.request->address, 1, cfg_.map.request->name};
    if (transport_.read_block(b, e) != Io::kOk) return;
    request_counter_ = static_cast<int>(transport_.image().get(*cfg_.map.request));
  }
  // Before anything else: the stop owed since the link dropped during a move.
  if (!deliver_owed_stop()) return;
  next_status_ = Clock::now();
}

void Handshake::on_link_lost(const std::string& why) {
  if (!move_) return;
  owe_stop("the link dropped during a move");
  finish_move({ErrorCode::kNotConnected,
               "link lost during the move: " + why + " (a stop is sent first when the link is back)", 0});
}

// Writes the command register, then bumps the request counter (if the map has one).
Io Handshake::send_command(int code, Error& err) {
  Io io = transport_.write({{&cfg_.map.command, static_cast<double>(code)}}, err);
  if (io != Io::kOk || !cfg_.map.request) return io;
  request_counter_ = (request_counter_ + 1) & 0xFFFF;
  return transport_.write({{&*cfg_.map.request, static_cast<double>(request_counter_)}}, err);
}

// Sends stop; a stop that cannot be sent is owed (sent first on the next connection).
void Handshake::send_stop(const std::string& why) {
  Error err;
  if (send_command(cfg_.map.stop_code, err) == Io::kOk) return;
  owe_stop(why + " (stop not sent: " + err.message + ")");
}

void Handshake::owe_stop(const std::string& why) {
  if (!stop_owed_) spdlog::warn("robot[{}]: a stop is owed to the controller: {}", cfg_.map.name, why);
  stop_owed_ = true;
  stop_owed_why_ = why;
}

bool Handshake::deliver_owed_stop() {
  if (!stop_owed_) return true;
  if (!transport_.connected()) return false;
  Error err;
  if (send_command(cfg_.map.stop_code, err) != Io::kOk) {
    spdlog::warn("robot[{}]: the owed stop could not be sent: {}", cfg_.map.name, err.message);
    return false;
  }
  stop_owed_ = false;
  spdlog::warn("robot[{}]: stop sent before any other command on the new connection ({})", cfg_.map.name,
               stop_owed_why_);
  return true;
}

void Handshake::start_move(const robot::MoveRequest& request, robot::MoveCallback done) {
  auto fail = [&](const Error& e) {
    if (done) deliver_([cb = std::move(done), e] { cb(robot::MoveResult{e, milliseconds{0}}); });
  };
  if (move_) return fail({ErrorCode::kBusy, "another move is in progress", 0});
  if (!deliver_owed_stop()) {
    return fail({ErrorCode::kNotConnected,
                 "move not sent: the stop owed to the controller (" + stop_owed_why_ + ") could not be sent yet", 0});
  }
  if (auto stale = heartbeat_.stale(Clock::now())) {
    return fail({ErrorCode::kStale, "move not sent: " + stale->message, 0});
  }
  // Encode everything first: a value that does not fit is refused before anything is sent.
  std::vector<RegisterWrite> values;
  try {
    values = encode_move(cfg_.map, tool_, request);
  } catch (const RegisterError& e) {
    return fail({ErrorCode::kOutOfLimits, std::string("move not sent: ") + e.what(), 0});
  }
  Error err;
  if (transport_.write(values, err) != Io::kOk || send_command(cfg_.map.move_code, err) != Io::kOk) {
    return fail(err);
  }
  ActiveMove m;
  m.request = request;
  m.cb = std::move(done);
  m.started = Clock::now();
  m.deadline = m.started + request.timeout;
  if (cfg_.map.ack) m.expected_ack = request_counter_;
  move_ = std::move(m);
  next_move_poll_ = Clock::now() + cfg_.poll_period;
  link_.set(LinkState::kMoving, "", 0);
  spdlog::info("robot[{}]: move sent (speed {} m/s)", cfg_.map.name, request.speed_m_s);
}

void Handshake::stop(robot::StopCallback done) {
  Error err;
  if (send_command(cfg_.map.stop_code, err) != Io::kOk) {
    owe_stop("a stop asked for could not be sent: " + err.message);
    if (done) deliver_([cb = std::move(done), err] { cb(err); });
    return;
  }
  stop_owed_ = false;
  if (move_) {
    move_->stop_sent = true;
    if (cfg_.map.ack) move_->expected_ack = request_counter_;
    next_move_poll_ = Clock::now();
  }
  spdlog::info("robot[{}]: stop sent", cfg_.map.name);
  deliver_([cb = std::move(done)] {
    if (cb) cb(Error::none());
  });
}

// Reads and decodes status/reason/ack/flags/heartbeat; an error when any of it fails.
std::optional<Error> Handshake::read_status(StatusReading& s) {
  Error err;
  if (transport_.read(status_plan_, err) != Io::kOk) return err;
  const auto now = Clock::now();
  heartbeat_.observe(transport_.image(), now);
  if (auto stale = heartbeat_.stale(now)) return stale;
  try {
    s = decode_status(cfg_.map, transport_.image());
  } catch (const std::exception& e) {
    return Error{ErrorCode::kProtocol, std::string("decoding the status: ") + e.what(), 0};
  }
  if (!s.kind) {
    return Error{ErrorCode::kProtocol,
                 cfg_.map.status.describe() + ": value " + std::to_string(s.raw) +
                     " is not a status code of map '" + cfg_.map.name + "'",
                 0};
  }
  return std::nullopt;
}

void Handshake::poll_due() {
  if (transport_.connected() && move_ && Clock::now() >= next_move_poll_) poll_move();
  if (transport_.connected() && !move_ && Clock::now() >= next_status_) poll_status();
}

void Handshake::poll_status() {
  next_status_ = Clock::now() + cfg_.status_period;
  StatusReading s;
  if (auto e = read_status(s)) {
    if (transport_.connected()) {
      link_.set(e->code == ErrorCode::kStale ? LinkState::kFault : link_.state(), e->message, 0);
    }
    return;
  }
  switch (*s.kind) {
    case StatusKind::kFault: link_.set(LinkState::kFault, s.reason.empty() ? "fault" : s.reason, s.reason_code); break;
    case StatusKind::kEmergencyStop:
      link_.set(LinkState::kEmergencyStop, s.reason.empty() ? "emergency stop" : s.reason, s.reason_code);
      break;
    case StatusKind::kMoving: link_.set(LinkState::kMoving, "", 0); break;
    default: link_.set(LinkState::kReady, "", 0); break;
  }
}

void Handshake::poll_move() {
  next_move_poll_ = Clock::now() + cfg_.poll_period;
  StatusReading s;
  const auto now = Clock::now();
  if (auto e = read_status(s)) {
    if (!move_) return;  // the link dropped and the move already completed
    if (e->code == ErrorCode::kStale || e->code == ErrorCode::kProtocol) {
      send_stop("the move failed: " + e->message);
      link_.set(LinkState::kFault, e->message, 0);
      finish_move(*e);
      return;
    }
    if (now < move_->deadline) return;  // a lone timeout: try again on the next poll
  }
  if (!move_) return;
  if (s.kind) move_->last_status = std::string(to_string(*s.kind)) + " (" + std::to_string(s.raw) + ")";
  const bool acknowledged = !move_->expected_ack || (s.ack && *s.ack == *move_->expected_ack);
  if (s.kind && acknowledged && end_on_status(s, now)) return;
  if (now >= move_->deadline) end_on_timeout(acknowledged);
}

// Ends the move if the (acknowledged) status says it has ended; true when it did.
bool Handshake::end_on_status(const StatusReading& s, Clock::time_point now) {
  const std::string why = s.reason.empty() ? "no reason given" : s.reason;
  switch (*s.kind) {
    case StatusKind::kMoving: move_->seen_moving = true; return false;
    case StatusKind::kDone:
      if (!(move_->expected_ack || move_->seen_moving || now - move_->started >= cfg_.start_grace)) return false;
      link_.set(LinkState::kReady, "", 0);
      finish_move(move_->stop_sent ? Error{ErrorCode::kAborted, "stopped on request", 0} : Error::none());
      return true;
    case StatusKind::kAborted:
      link_.set(LinkState::kReady, "", 0);
      finish_move({ErrorCode::kAborted,
                   (move_->stop_sent ? "stopped on request" : "aborted by the controller") +
                       (s.reason.empty() ? std::string() : ": " + s.reason),
                   s.reason_code});
      return true;
    case StatusKind::kFault:
      link_.set(LinkState::kFault, s.reason.empty() ? "fault" : s.reason, s.reason_code);
      finish_move({ErrorCode::kFault, "controller fault during the move: " + why, s.reason_code});
      return true;
    case StatusKind::kEmergencyStop:
      link_.set(LinkState::kEmergencyStop, s.reason.empty() ? "emergency stop" : s.reason, s.reason_code);
      finish_move({ErrorCode::kEmergencyStop, "emergency stop during the move: " + why, s.reason_code});
      return true;
    case StatusKind::kRefused:
      link_.set(LinkState::kReady, "", 0);
      finish_move({ErrorCode::kRefused, "controller refused the move: " + why, s.reason_code});
      return true;
    case StatusKind::kIdle: return false;
  }
  return false;
}

void Handshake::end_on_timeout(bool acknowledged) {
  send_stop("the move timed out");
  if (!move_) return;
  std::ostringstream os;
  os << "move did not complete within " << move_->request.timeout.count() << " ms (last status "
     << move_->last_status << (acknowledged ? "" : ", command never acknowledged") << "); stop sent";
  link_.set(LinkState::kReady, "", 0);
  finish_move({ErrorCode::kTimeout, os.str(), 0});
}

void Handshake::finish_move(const Error& e) {
  if (!move_) return;
  const auto dur = std::chrono::duration_cast<milliseconds>(Clock::now() - move_->started);
  auto cb = std::move(move_->cb);
  move_.reset();
  if (e.ok()) {
    spdlog::info("robot[{}]: move done in {} ms", cfg_.map.name, dur.count());
  } else {
    spdlog::warn("robot[{}]: move failed ({}): {}", cfg_.map.name, robot::to_string(e.code), e.message);
  }
  if (cb) deliver_([cb = std::move(cb), e, dur] { cb(robot::MoveResult{e, dur}); });
}

void Handshake::shut_down() {
  // Never leave the robot moving on our command.
  if (transport_.connected() && move_) {
    Error ignored;
    send_command(cfg_.map.stop_code, ignored);
  }
  finish_move({ErrorCode::kShutdown, "driver shut down during the move", 0});
}

}  // namespace handeye::modbus::detail
