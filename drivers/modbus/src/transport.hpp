// The Modbus/TCP transport of the Modbus robot driver: one libmodbus connection to one unit, its
// framing (reads grouped into blocks, writes into contiguous runs), the response timeout, and the
// reconnect with backoff. It knows registers and words, not what they mean (register_image.hpp)
// nor in which order commands go (handshake.hpp). Private to drivers/modbus; libmodbus stays in
// transport.cpp.
//
// Contract (all calls on the driver's thread, except LinkBoard, which any thread may read):
// - Every transaction is bounded by response_timeout. A reply that comes too late is never taken
//   for a later request's: it is flushed when the request fails and again before the next one,
//   and one that comes while the next is waiting (libmodbus: "Invalid data", its transaction id
//   not the request's) is discarded with that request's own reply, and the request sent once more. A device exception (the unit answered, but refused) is
//   Io::kProtocol and leaves the link up; a timeout is Io::kProtocol until
//   max_consecutive_timeouts of them in a row, then the link is dropped (Io::kLinkDown), as it is
//   at once on any other failure (broken connection, malformed frame after the timeouts).
// - A dropped link calls on_drop(why) after the connection is closed and before the link is
//   reported kDisconnected; connect() is then due after the backoff, which starts at
//   backoff_initial, doubles per failed attempt up to backoff_max, and returns to backoff_initial
//   only once a transaction on a new connection has succeeded.
// - Reads land in image() at their protocol addresses; nothing else writes it.
// - Every error message names the registers (by address range and map name) and libmodbus's text.
#pragma once

#include <functional>
#include <mutex>
#include <string>
#include <vector>

#include "handeye/modbus/codec.hpp"
#include "handeye/modbus/modbus_robot.hpp"
#include "handeye/robot/robot.hpp"

struct _modbus;  // libmodbus's context (modbus_t), kept opaque here

namespace handeye::modbus::detail {

/// A run of registers read in one request.
struct Block {
  Table table;
  int start;
  int count;
  std::string names;  ///< the map names of the registers in it, for messages
};

/// Groups registers into as few reads as possible (<= 125 registers a read, gaps <= 16).
std::vector<Block> plan_reads(std::vector<const RegisterSpec*> regs);
/// "input registers 10-15 (pose.x,pose.y)".
std::string block_text(const Block& b);

/// One value to write: a holding register and its SI value (encoded by the transport).
struct RegisterWrite {
  const RegisterSpec* spec;
  double value_si;
};

/// A transaction's outcome: done, failed with the link still up, or failed and the link dropped.
enum class Io { kOk, kProtocol, kLinkDown };

/// The link status the driver reports, shared between the driver's thread and its callers.
class LinkBoard {
 public:
  [[nodiscard]] robot::LinkStatus get() const;
  [[nodiscard]] robot::LinkState state() const;
  void set(robot::LinkState state, std::string reason, int code);
  void count_reconnect();

 private:
  mutable std::mutex mu_;
  robot::LinkStatus link_;
};

class Transport {
 public:
  using DropHandler = std::function<void(const std::string& why)>;

  /// cfg and link must outlive the transport; on_drop is called on every dropped link.
  Transport(const ModbusRobotConfig& cfg, LinkBoard& link, DropHandler on_drop);
  ~Transport();
  Transport(const Transport&) = delete;
  Transport& operator=(const Transport&) = delete;

  [[nodiscard]] bool connected() const { return ctx_ != nullptr; }
  /// When the next connect() is due (meaningful while not connected).
  [[nodiscard]] robot::Clock::time_point next_connect() const { return next_connect_; }
  /// Due from the start: the first connect() is not delayed.
  void connect_now() { next_connect_ = robot::Clock::now(); }

  /// Opens the connection; true when it is open (link kReady), false when the attempt failed and
  /// the next one is scheduled (link kDisconnected, naming host, port and the reason).
  bool connect();
  /// Closes the connection (on_drop is called); reconnect schedules the next attempt, otherwise
  /// the link stays kDisconnected with why.
  void disconnect(const std::string& why, bool reconnect);

  Io read_block(const Block& b, robot::Error& err);
  Io read(const std::vector<Block>& plan, robot::Error& err);
  /// Writes holding registers in contiguous runs, in ascending address order. Throws
  /// RegisterError (before anything is sent) if a value does not fit its register.
  Io write(const std::vector<RegisterWrite>& values, robot::Error& err);

  /// The registers as last read.
  [[nodiscard]] const RegisterImage& image() const { return image_; }

 private:
  Io transact(const std::string& what, const std::function<int()>& call, int expected, robot::Error& err);
  bool drain_stale_replies();
  Io io_failure(const std::string& what, robot::Error& err);
  void succeeded();
  void schedule_reconnect(const std::string& why);

  const ModbusRobotConfig& cfg_;
  LinkBoard& link_;
  DropHandler on_drop_;
  _modbus* ctx_ = nullptr;
  RegisterImage image_;
  robot::Clock::time_point next_connect_;
  std::chrono::milliseconds backoff_;
  int consecutive_timeouts_ = 0;
  bool ever_connected_ = false;
  bool proven_ = false;  ///< a transaction succeeded on this connection
  bool late_reply_possible_ = false;  ///< a transaction failed since the last that succeeded
};

}  // namespace handeye::modbus::detail
