#include "transport.hpp"

#include <modbus/modbus-tcp.h>
#include <modbus/modbus.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <map>
#include <sstream>

namespace handeye::modbus::detail {

using robot::Clock;
using robot::Error;
using robot::ErrorCode;
using robot::LinkState;

std::vector<Block> plan_reads(std::vector<const RegisterSpec*> regs) {
  std::sort(regs.begin(), regs.end(), [](const RegisterSpec* a, const RegisterSpec* b) {
    return std::pair(a->table, a->address) < std::pair(b->table, b->address);
  });
  std::vector<Block> out;
  for (const RegisterSpec* r : regs) {
    const int end = r->address + r->width();
    if (!out.empty() && out.back().table == r->table &&
        r->address <= out.back().start + out.back().count + 16 &&
        end - out.back().start <= MODBUS_MAX_READ_REGISTERS) {
      Block& b = out.back();
      b.count = std::max(b.count, end - b.start);
      b.names += "," + r->name;
    } else {
      out.push_back({r->table, r->address, r->width(), r->name});
    }
  }
  return out;
}

std::string block_text(const Block& b) {
  std::ostringstream os;
  os << to_string(b.table) << " registers " << b.start << "-" << (b.start + b.count - 1) << " ("
     << b.names << ")";
  return os.str();
}

// ---- LinkBoard ----

robot::LinkStatus LinkBoard::get() const {
  std::lock_guard lk(mu_);
  return link_;
}

LinkState LinkBoard::state() const {
  std::lock_guard lk(mu_);
  return link_.state;
}

void LinkBoard::set(LinkState state, std::string reason, int code) {
  std::lock_guard lk(mu_);
  link_.state = state;
  link_.reason = std::move(reason);
  link_.reason_code = code;
}

void LinkBoard::count_reconnect() {
  std::lock_guard lk(mu_);
  ++link_.reconnects;
}

// ---- Transport ----

Transport::Transport(const ModbusRobotConfig& cfg, LinkBoard& link, DropHandler on_drop)
    : cfg_(cfg), link_(link), on_drop_(std::move(on_drop)), backoff_(cfg.backoff_initial) {}

Transport::~Transport() {
  if (ctx_ != nullptr) {
    modbus_close(ctx_);
    modbus_free(ctx_);
  }
}

bool Transport::connect() {
  ctx_ = modbus_new_tcp(cfg_.host.c_str(), cfg_.port);
  if (ctx_ == nullptr) {
    schedule_reconnect(std::string("modbus_new_tcp: ") + modbus_strerror(errno));
    return false;
  }
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(cfg_.response_timeout).count();
  modbus_set_response_timeout(ctx_, static_cast<std::uint32_t>(us / 1000000),
                              static_cast<std::uint32_t>(us % 1000000));
  modbus_set_slave(ctx_, cfg_.unit_id);
  if (modbus_connect(ctx_) != 0) {
    const std::string why = modbus_strerror(errno);
    modbus_free(ctx_);
    ctx_ = nullptr;
    schedule_reconnect("connect to " + cfg_.host + ":" + std::to_string(cfg_.port) + " failed: " + why);
    return false;
  }
  consecutive_timeouts_ = 0;
  late_reply_possible_ = false;
  proven_ = false;  // the backoff resets only once a transaction has succeeded
  link_.set(LinkState::kReady, "", 0);
  spdlog::info("robot[{}]: connected to {}:{}", cfg_.map.name, cfg_.host, cfg_.port);
  return true;
}

void Transport::schedule_reconnect(const std::string& why) {
  spdlog::warn("robot[{}]: {}; retrying in {} ms", cfg_.map.name, why, backoff_.count());
  link_.set(LinkState::kDisconnected, why, 0);
  next_connect_ = Clock::now() + backoff_;
  backoff_ = std::min(backoff_ * 2, cfg_.backoff_max);
}

void Transport::disconnect(const std::string& why, bool reconnect) {
  if (ctx_ != nullptr) {
    modbus_close(ctx_);
    modbus_free(ctx_);
    ctx_ = nullptr;
  }
  if (on_drop_) on_drop_(why);
  if (reconnect) {
    schedule_reconnect(why);
  } else {
    link_.set(LinkState::kDisconnected, why, 0);
  }
}

// Classifies a libmodbus failure; fills err (naming what) and drops the link when needed.
Io Transport::io_failure(const std::string& what, Error& err) {
  const int e = errno;
  const std::string msg = what + ": " + modbus_strerror(e);
  if (e >= EMBXILFUN && e <= EMBXGTAR) {  // the device answered with an exception
    consecutive_timeouts_ = 0;
    err = {ErrorCode::kProtocol, msg, 0};
    return Io::kProtocol;
  }
  if (e == ETIMEDOUT || e == EMBBADDATA || e == EMBMDATA || e == EMBBADEXC || e == EMBUNKEXC) {
    if (ctx_ != nullptr) modbus_flush(ctx_);  // drop a late reply so it is not taken for the next
    late_reply_possible_ = true;              // and again before the next request (it may be later still)
    if (++consecutive_timeouts_ < cfg_.max_consecutive_timeouts) {
      err = {ErrorCode::kTimeout, msg, 0};
      return Io::kProtocol;
    }
  }
  err = {e == ETIMEDOUT ? ErrorCode::kTimeout : ErrorCode::kNotConnected, msg, 0};
  disconnect(msg, true);
  return Io::kLinkDown;
}

// A transaction succeeded: the connection is proven, the backoff starts again from the bottom.
void Transport::succeeded() {
  consecutive_timeouts_ = 0;
  late_reply_possible_ = false;  // the unit answers in order: an older reply can no longer come
  if (proven_) return;
  proven_ = true;
  backoff_ = cfg_.backoff_initial;
  if (ever_connected_) link_.count_reconnect();
  ever_connected_ = true;
}

// Reads and discards every reply that comes until none has come for one response timeout (at most
// kMaxStale of them). True when the connection ended quiet; false, errno set, when it broke.
bool Transport::drain_stale_replies() {
  constexpr int kMaxStale = 16;
  std::uint8_t frame[MODBUS_TCP_MAX_ADU_LENGTH];
  for (int n = 0; n < kMaxStale; ++n) {
    if (modbus_receive_confirmation(ctx_, frame) == -1) return errno == ETIMEDOUT;
    spdlog::warn("robot[{}]: discarded a late reply (one that came after its request had timed out)",
                 cfg_.map.name);
  }
  errno = EMBBADDATA;
  return false;
}

// One request and its reply; call() returns libmodbus's count, `expected` on success.
// A reply whose transaction id is not the request's (EMBBADDATA) is a late answer to an earlier,
// timed-out request, and the answer to this one comes after it: both are drained and the request
// is sent once more, so that a late reply costs one response timeout and not the link.
Io Transport::transact(const std::string& what, const std::function<int()>& call, int expected, Error& err) {
  if (late_reply_possible_) modbus_flush(ctx_);  // one that came between the requests
  int rc = call();
  if (rc == -1 && errno == EMBBADDATA) {
    if (!drain_stale_replies()) return io_failure(what + " (draining late replies)", err);
    rc = call();
  }
  if (rc != expected) {
    if (rc >= 0) errno = EMBMDATA;
    return io_failure(what, err);
  }
  succeeded();
  return Io::kOk;
}

Io Transport::read_block(const Block& b, Error& err) {
  std::uint16_t* dest = image_.table(b.table).data() + b.start;
  return transact("reading " + block_text(b), [&] {
    return b.table == Table::kHolding ? modbus_read_registers(ctx_, b.start, b.count, dest)
                                      : modbus_read_input_registers(ctx_, b.start, b.count, dest);
  }, b.count, err);
}

Io Transport::read(const std::vector<Block>& plan, Error& err) {
  for (const Block& b : plan) {
    const Io io = read_block(b, err);
    if (io != Io::kOk) return io;
  }
  return Io::kOk;
}

Io Transport::write(const std::vector<RegisterWrite>& values, Error& err) {
  std::map<int, std::uint16_t> words;
  std::map<int, std::string> names;
  for (const auto& [spec, v] : values) {
    std::uint16_t w[2] = {0, 0};
    encode(*spec, v, std::span<std::uint16_t>(w, 2));  // may throw RegisterError
    for (int i = 0; i < spec->width(); ++i) {
      words[spec->address + i] = w[i];
      names[spec->address + i] = spec->name;
    }
  }
  auto it = words.begin();
  while (it != words.end()) {
    const int start = it->first;
    std::vector<std::uint16_t> run;
    std::string run_names;
    while (it != words.end() && it->first == start + static_cast<int>(run.size()) &&
           run.size() < MODBUS_MAX_WRITE_REGISTERS) {
      run.push_back(it->second);
      if (run_names.find(names[it->first]) == std::string::npos) {
        run_names += (run_names.empty() ? "" : ",") + names[it->first];
      }
      ++it;
    }
    const int n = static_cast<int>(run.size());
    std::ostringstream os;
    os << "writing holding registers " << start << "-" << (start + n - 1) << " (" << run_names << ")";
    // Sent again after a late reply (transact): writing the same values twice leaves the same registers.
    const Io io = transact(os.str(), [&] {
      return n == 1 ? modbus_write_register(ctx_, start, run[0]) : modbus_write_registers(ctx_, start, n, run.data());
    }, n, err);
    if (io != Io::kOk) return io;
  }
  return Io::kOk;
}

}  // namespace handeye::modbus::detail
