#include "handeye/modbus/register_map.hpp"

#include <algorithm>
#include <fstream>
#include <set>
#include <sstream>

#include <toml++/toml.h>

namespace handeye::modbus {
namespace {

// Context for messages: "<file>: key 'pose.x.address' (line 12): <what>".
struct Ctx {
  const std::string& origin;

  [[noreturn]] void fail(const std::string& key, const toml::node* node,
                         const std::string& what) const {
    std::ostringstream os;
    os << origin << ": key '" << key << "'";
    if (node != nullptr && node->source().begin.line > 0) {
      os << " (line " << node->source().begin.line << ")";
    }
    os << ": " << what;
    throw MapError(os.str());
  }
};

std::string join(const std::string& a, const std::string& b) { return a.empty() ? b : a + "." + b; }

void check_keys(const Ctx& c, const toml::table& t, const std::string& path,
                std::initializer_list<std::string_view> allowed) {
  for (auto&& [k, v] : t) {
    if (std::find(allowed.begin(), allowed.end(), k.str()) == allowed.end()) {
      std::string list;
      for (auto a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      c.fail(join(path, std::string(k.str())), &v, "unknown key (expected one of: " + list + ")");
    }
  }
}

const toml::table* get_table(const Ctx& c, const toml::table& parent, const std::string& path,
                             std::string_view key, bool required) {
  const toml::node* n = parent.get(key);
  if (n == nullptr) {
    if (required) c.fail(join(path, std::string(key)), nullptr, "missing (a table is required)");
    return nullptr;
  }
  if (!n->is_table()) c.fail(join(path, std::string(key)), n, "must be a table");
  return n->as_table();
}

std::optional<std::string> get_string(const Ctx& c, const toml::table& t, const std::string& path,
                                      std::string_view key, bool required) {
  const toml::node* n = t.get(key);
  if (n == nullptr) {
    if (required) c.fail(join(path, std::string(key)), nullptr, "missing (a string is required)");
    return std::nullopt;
  }
  if (!n->is_string()) c.fail(join(path, std::string(key)), n, "must be a string");
  return n->as_string()->get();
}

std::optional<double> get_number(const Ctx& c, const toml::table& t, const std::string& path,
                                 std::string_view key, bool required) {
  const toml::node* n = t.get(key);
  if (n == nullptr) {
    if (required) c.fail(join(path, std::string(key)), nullptr, "missing (a number is required)");
    return std::nullopt;
  }
  if (n->is_integer()) return static_cast<double>(n->as_integer()->get());
  if (n->is_floating_point()) return n->as_floating_point()->get();
  c.fail(join(path, std::string(key)), n, "must be a number");
}

std::optional<std::int64_t> get_int(const Ctx& c, const toml::table& t, const std::string& path,
                                    std::string_view key, bool required, std::int64_t lo,
                                    std::int64_t hi) {
  const toml::node* n = t.get(key);
  const std::string full = join(path, std::string(key));
  if (n == nullptr) {
    if (required) c.fail(full, nullptr, "missing (an integer is required)");
    return std::nullopt;
  }
  if (!n->is_integer()) c.fail(full, n, "must be an integer");
  const std::int64_t v = n->as_integer()->get();
  if (v < lo || v > hi) {
    c.fail(full, n, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                        std::to_string(v));
  }
  return v;
}

std::vector<int> get_codes(const Ctx& c, const toml::table& t, const std::string& path,
                           std::string_view key) {
  const toml::node* n = t.get(key);
  const std::string full = join(path, std::string(key));
  std::vector<int> out;
  if (n == nullptr) return out;
  auto one = [&](const toml::node& e) {
    if (!e.is_integer()) c.fail(full, &e, "must be an integer or an array of integers");
    const std::int64_t v = e.as_integer()->get();
    if (v < 0 || v > 0xFFFFFFFFLL) c.fail(full, &e, "code " + std::to_string(v) + " out of range");
    out.push_back(static_cast<int>(v));
  };
  if (const auto* arr = n->as_array()) {
    for (const auto& e : *arr) one(e);
  } else {
    one(*n);
  }
  return out;
}

struct Defaults {
  std::optional<Table> table;
  std::optional<ValueType> type;
  std::optional<WordOrder> order;
};

template <class F>
auto parse_enum(const Ctx& c, const std::string& key, const toml::node* n, F&& parse) {
  try {
    return parse(n->as_string()->get());
  } catch (const std::invalid_argument& e) {
    c.fail(key, n, e.what());
  }
}

RegisterSpec parse_register(const Ctx& c, const toml::node* n, const std::string& key,
                            const Defaults& d) {
  if (n == nullptr) c.fail(key, nullptr, "missing (a register { table, address, type, ... })");
  const toml::table* t = n->as_table();
  if (t == nullptr) c.fail(key, n, "must be an inline table { table, address, type, ... }");
  check_keys(c, *t, key, {"table", "address", "type", "scale", "unit", "order"});
  RegisterSpec r;
  r.name = key;
  auto enum_field = [&](std::string_view field, auto def, auto parser) {
    const toml::node* f = t->get(field);
    const std::string fk = join(key, std::string(field));
    if (f == nullptr) {
      if (!def) c.fail(fk, nullptr, "missing (and no [defaults]." + std::string(field) + ")");
      return *def;
    }
    if (!f->is_string()) c.fail(fk, f, "must be a string");
    return parse_enum(c, fk, f, parser);
  };
  r.table = enum_field("table", d.table, parse_table);
  r.type = enum_field("type", d.type, parse_value_type);
  r.order = d.order.value_or(WordOrder::kABCD);
  if (t->get("order") != nullptr) r.order = enum_field("order", d.order, parse_word_order);
  r.address = static_cast<std::uint16_t>(*get_int(c, *t, key, "address", true, 0, 65535));
  if (r.address + r.width() > 65536) c.fail(key + ".address", t->get("address"), "value runs past 65535");
  r.scale = get_number(c, *t, key, "scale", false).value_or(1.0);
  if (r.scale == 0.0) c.fail(key + ".scale", t->get("scale"), "must not be zero");
  if (auto u = get_string(c, *t, key, "unit", false)) {
    r.unit = parse_enum(c, key + ".unit", t->get("unit"), parse_unit);
  }
  return r;
}

std::optional<RegisterSpec> parse_optional_register(const Ctx& c, const toml::table& parent,
                                                    const std::string& path, std::string_view key,
                                                    const Defaults& d) {
  const toml::node* n = parent.get(key);
  if (n == nullptr) return std::nullopt;
  return parse_register(c, n, join(path, std::string(key)), d);
}

void parse_pose_block(const Ctx& c, const toml::table& t, const std::string& path,
                      const Defaults& d, RotationFormat& rot, std::vector<RegisterSpec>& regs) {
  const auto rs = get_string(c, t, path, "rotation", true);
  try {
    rot = RotationFormat::parse(*rs);
  } catch (const std::invalid_argument& e) {
    c.fail(path + ".rotation", t.get("rotation"), e.what());
  }
  static constexpr std::string_view kNames[] = {"x", "y", "z", "r1", "r2", "r3", "r4"};
  const int n = 3 + rot.count();
  for (int i = 0; i < n; ++i) {
    regs.push_back(parse_register(c, t.get(kNames[i]), join(path, std::string(kNames[i])), d));
  }
  if (rot.count() == 3 && t.get("r4") != nullptr) {
    c.fail(path + ".r4", t.get("r4"), "only a quaternion rotation has a fourth register");
  }
}

void check_overlaps(const RegisterMap& m) {
  const auto regs = m.all_registers();
  for (std::size_t i = 0; i < regs.size(); ++i) {
    for (std::size_t j = i + 1; j < regs.size(); ++j) {
      const RegisterSpec& a = *regs[i];
      const RegisterSpec& b = *regs[j];
      if (a.table != b.table) continue;
      const int a0 = a.address, a1 = a.address + a.width();
      const int b0 = b.address, b1 = b.address + b.width();
      if (a0 < b1 && b0 < a1) {
        throw MapError(m.origin + ": key '" + b.name + "': " + b.describe() + " overlaps '" +
                       a.name + "' " + a.describe());
      }
    }
  }
}

}  // namespace

std::string_view to_string(StatusKind k) {
  switch (k) {
    case StatusKind::kIdle: return "idle";
    case StatusKind::kMoving: return "moving";
    case StatusKind::kDone: return "done";
    case StatusKind::kAborted: return "aborted";
    case StatusKind::kFault: return "fault";
    case StatusKind::kEmergencyStop: return "estop";
    case StatusKind::kRefused: return "refused";
  }
  return "?";
}

std::optional<StatusKind> RegisterMap::classify_status(int code) const {
  for (const auto& [kind, codes] : status_codes) {
    if (std::find(codes.begin(), codes.end(), code) != codes.end()) return kind;
  }
  return std::nullopt;
}

std::optional<int> RegisterMap::code_of(StatusKind kind) const {
  auto it = status_codes.find(kind);
  if (it == status_codes.end() || it->second.empty()) return std::nullopt;
  return it->second.front();
}

std::string RegisterMap::reason_text(int code) const {
  auto it = reasons.find(code);
  std::string s = "reason " + std::to_string(code);
  if (it != reasons.end()) s += ": " + it->second;
  return s;
}

std::string RegisterMap::fault_flags_text(std::uint32_t flags) const {
  std::string s;
  for (int bit = 0; bit < 32; ++bit) {
    if ((flags >> bit & 1u) == 0) continue;
    auto it = fault_bits.find(bit);
    s += (s.empty() ? "" : "; ") +
         (it != fault_bits.end() ? it->second : "fault bit " + std::to_string(bit));
  }
  return s;
}

std::vector<const RegisterSpec*> RegisterMap::all_registers() const {
  std::vector<const RegisterSpec*> v;
  for (const auto& r : pose) v.push_back(&r);
  for (const auto& r : target) v.push_back(&r);
  for (const auto* o : {&speed, &angular_speed, &request, &ack, &reason, &fault_flags, &heartbeat}) {
    if (o->has_value()) v.push_back(&**o);
  }
  for (const auto& k : move_constants) v.push_back(&k.reg);
  v.push_back(&command);
  v.push_back(&status);
  return v;
}

namespace {

toml::table parse_toml(std::string_view toml_text, const std::string& origin) {
  try {
    return toml::parse(toml_text, origin);
  } catch (const toml::parse_error& e) {
    std::ostringstream os;
    os << origin << ": TOML syntax error at line " << e.source().begin.line << ", column "
       << e.source().begin.column << ": " << e.description();
    throw MapError(os.str());
  }
}

Defaults parse_defaults(const Ctx& c, const toml::table& root) {
  Defaults d;
  const auto* dt = get_table(c, root, "", "defaults", false);
  if (dt == nullptr) return d;
  check_keys(c, *dt, "defaults", {"table", "type", "order"});
  if (get_string(c, *dt, "defaults", "table", false))
    d.table = parse_enum(c, "defaults.table", dt->get("table"), parse_table);
  if (get_string(c, *dt, "defaults", "type", false))
    d.type = parse_enum(c, "defaults.type", dt->get("type"), parse_value_type);
  if (get_string(c, *dt, "defaults", "order", false))
    d.order = parse_enum(c, "defaults.order", dt->get("order"), parse_word_order);
  return d;
}

/// [pose]: where the controller reports the flange (or TCP) pose.
void parse_pose_section(const Ctx& c, const toml::table& root, const Defaults& d, RegisterMap& m) {
  const auto* pt = get_table(c, root, "", "pose", true);
  check_keys(c, *pt, "pose", {"frame", "rotation", "x", "y", "z", "r1", "r2", "r3", "r4"});
  const std::string frame = get_string(c, *pt, "pose", "frame", false).value_or("flange");
  if (frame != "flange" && frame != "tcp") {
    c.fail("pose.frame", pt->get("frame"), "must be \"flange\" or \"tcp\", got \"" + frame + "\"");
  }
  m.reports_tcp = frame == "tcp";
  parse_pose_block(c, *pt, "pose", d, m.pose_rotation, m.pose);
}

/// target.constants: registers written with a fixed value with every move.
void parse_move_constants(const Ctx& c, const toml::table& tt, const Defaults& d, RegisterMap& m) {
  const toml::node* kn = tt.get("constants");
  if (kn == nullptr) return;
  const auto* arr = kn->as_array();
  if (arr == nullptr) c.fail("target.constants", kn, "must be an array of tables");
  for (std::size_t i = 0; i < arr->size(); ++i) {
    const std::string key = "target.constants[" + std::to_string(i) + "]";
    const toml::node& e = *arr->get(i);
    const auto* et = e.as_table();
    if (et == nullptr) c.fail(key, &e, "must be a table { register = {...}, value = N }");
    check_keys(c, *et, key, {"register", "value", "name"});
    RegisterMap::Constant k;
    k.reg = parse_register(c, et->get("register"), key + ".register", d);
    if (auto nm = get_string(c, *et, key, "name", false)) k.reg.name = "target." + *nm;
    k.value = *get_number(c, *et, key, "value", true);
    m.move_constants.push_back(k);
  }
}

/// [target]: the commanded pose, speeds and constants.
void parse_target_section(const Ctx& c, const toml::table& root, const Defaults& d, RegisterMap& m) {
  const auto* tt = get_table(c, root, "", "target", true);
  check_keys(c, *tt, "target",
             {"rotation", "x", "y", "z", "r1", "r2", "r3", "r4", "speed", "angular_speed",
              "angular_speed_rad_s", "constants"});
  parse_pose_block(c, *tt, "target", d, m.target_rotation, m.target);
  m.speed = parse_optional_register(c, *tt, "target", "speed", d);
  m.angular_speed = parse_optional_register(c, *tt, "target", "angular_speed", d);
  m.angular_speed_rad_s =
      get_number(c, *tt, "target", "angular_speed_rad_s", false).value_or(m.angular_speed_rad_s);
  // The angular speed written with every move must survive the register's resolution (a value
  // below one count would go out as 0, or rounded up: issue 12's speed-resolution class).
  if (m.angular_speed && m.angular_speed->quantum_si() > 0 &&
      m.angular_speed_rad_s < m.angular_speed->quantum_si() * (1.0 - 1e-9)) {
    c.fail("target.angular_speed_rad_s", tt->get("angular_speed_rad_s"),
           "the angular speed written with every move, " + std::to_string(m.angular_speed_rad_s) +
               " rad/s, is below the resolution of " + m.angular_speed->describe() + " (" +
               std::to_string(m.angular_speed->quantum_si()) + " rad/s): it would be written as 0");
  }
  parse_move_constants(c, *tt, d, m);
}

/// [command]: the command register, its codes and the optional request/ack handshake.
void parse_command_section(const Ctx& c, const toml::table& root, const Defaults& d, RegisterMap& m) {
  const auto* ct = get_table(c, root, "", "command", true);
  check_keys(c, *ct, "command", {"register", "move", "stop", "request", "ack"});
  m.command = parse_register(c, ct->get("register"), "command.register", d);
  m.command.name = "command";
  m.move_code = static_cast<int>(*get_int(c, *ct, "command", "move", true, 0, 65535));
  m.stop_code = static_cast<int>(*get_int(c, *ct, "command", "stop", true, 0, 65535));
  if (m.move_code == m.stop_code) c.fail("command.stop", ct->get("stop"), "equals command.move");
  m.request = parse_optional_register(c, *ct, "command", "request", d);
  m.ack = parse_optional_register(c, *ct, "command", "ack", d);
  if (m.request.has_value() != m.ack.has_value()) {
    c.fail(m.request ? "command.ack" : "command.request", nullptr,
           "request and ack come together: give both or neither");
  }
}

/// status.<kind> = codes: each code used once; moving, done and aborted are required.
void parse_status_codes(const Ctx& c, const toml::table& st, RegisterMap& m) {
  std::set<int> seen;
  for (StatusKind k : {StatusKind::kIdle, StatusKind::kMoving, StatusKind::kDone,
                       StatusKind::kAborted, StatusKind::kFault, StatusKind::kEmergencyStop,
                       StatusKind::kRefused}) {
    const std::string key(to_string(k));
    auto codes = get_codes(c, st, "status", key);
    for (int code : codes) {
      if (!seen.insert(code).second) {
        c.fail("status." + key, st.get(key), "code " + std::to_string(code) + " is used twice");
      }
    }
    if (!codes.empty()) m.status_codes[k] = codes;
  }
  for (StatusKind k : {StatusKind::kMoving, StatusKind::kDone, StatusKind::kAborted}) {
    if (!m.status_codes.count(k)) {
      c.fail("status." + std::string(to_string(k)), nullptr, "missing (a status code is required)");
    }
  }
}

/// status.reasons: integer code -> text.
void parse_reasons(const Ctx& c, const toml::table& st, RegisterMap& m) {
  const auto* rt = get_table(c, st, "status", "reasons", false);
  if (rt == nullptr) return;
  for (auto&& [k, v] : *rt) {
    const std::string key = "status.reasons." + std::string(k.str());
    int code = 0;
    try {
      std::size_t used = 0;
      code = std::stoi(std::string(k.str()), &used);
      if (used != k.str().size()) throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      c.fail(key, &v, "reason keys are integer codes, e.g. \"3\" = \"joint limit\"");
    }
    if (!v.is_string()) c.fail(key, &v, "must be a string");
    m.reasons[code] = v.as_string()->get();
  }
}

/// status.fault_flags: a bit field register, its bits' texts and the emergency-stop bits.
void parse_fault_flags(const Ctx& c, const toml::table& st, const Defaults& d, RegisterMap& m) {
  const auto* ft = get_table(c, st, "status", "fault_flags", false);
  if (ft == nullptr) return;
  check_keys(c, *ft, "status.fault_flags", {"register", "bits", "estop_bits"});
  m.fault_flags = parse_register(c, ft->get("register"), "status.fault_flags.register", d);
  m.fault_flags->name = "status.fault_flags";
  if (const auto* bt = get_table(c, *ft, "status.fault_flags", "bits", false)) {
    for (auto&& [k, v] : *bt) {
      const std::string key = "status.fault_flags.bits." + std::string(k.str());
      int bit = -1;
      try {
        bit = std::stoi(std::string(k.str()));
      } catch (const std::exception&) {
      }
      if (bit < 0 || bit > 31) c.fail(key, &v, "bit keys are integers 0..31");
      if (!v.is_string()) c.fail(key, &v, "must be a string");
      m.fault_bits[bit] = v.as_string()->get();
    }
  }
  m.estop_bits = get_codes(c, *ft, "status.fault_flags", "estop_bits");
  for (int b : m.estop_bits) {
    if (b > 31) c.fail("status.fault_flags.estop_bits", ft->get("estop_bits"), "bits are 0..31");
  }
}

/// [status]: the status register, its codes, reasons and fault flags.
void parse_status_section(const Ctx& c, const toml::table& root, const Defaults& d, RegisterMap& m) {
  const auto* st = get_table(c, root, "", "status", true);
  check_keys(c, *st, "status",
             {"register", "idle", "moving", "done", "aborted", "fault", "estop", "refused",
              "reason", "reasons", "fault_flags"});
  m.status = parse_register(c, st->get("register"), "status.register", d);
  m.status.name = "status";
  parse_status_codes(c, *st, m);
  m.reason = parse_optional_register(c, *st, "status", "reason", d);
  parse_reasons(c, *st, m);
  parse_fault_flags(c, *st, d, m);
}

/// [heartbeat]: optional counter register and its staleness limit.
void parse_heartbeat_section(const Ctx& c, const toml::table& root, const Defaults& d, RegisterMap& m) {
  const auto* ht = get_table(c, root, "", "heartbeat", false);
  if (ht == nullptr) return;
  check_keys(c, *ht, "heartbeat", {"register", "stale_after_ms"});
  m.heartbeat = parse_register(c, ht->get("register"), "heartbeat.register", d);
  m.heartbeat->name = "heartbeat";
  m.heartbeat_stale_ms =
      get_number(c, *ht, "heartbeat", "stale_after_ms", false).value_or(m.heartbeat_stale_ms);
  if (!(m.heartbeat_stale_ms > 0.0)) {
    c.fail("heartbeat.stale_after_ms", ht->get("stale_after_ms"), "must be positive");
  }
}

}  // namespace

RegisterMap parse_register_map(std::string_view toml_text, const std::string& origin) {
  const Ctx c{origin};
  const toml::table root = parse_toml(toml_text, origin);
  check_keys(c, root, "",
             {"name", "description", "source", "defaults", "pose", "target", "command", "status",
              "heartbeat"});
  RegisterMap m;
  m.origin = origin;
  m.name = *get_string(c, root, "", "name", true);
  m.description = get_string(c, root, "", "description", false).value_or("");
  m.source = get_string(c, root, "", "source", false).value_or("");
  const Defaults d = parse_defaults(c, root);
  parse_pose_section(c, root, d, m);
  parse_target_section(c, root, d, m);
  parse_command_section(c, root, d, m);
  parse_status_section(c, root, d, m);
  parse_heartbeat_section(c, root, d, m);
  check_overlaps(m);
  return m;
}

RegisterMap load_register_map(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw MapError(path + ": cannot open the register map file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return parse_register_map(ss.str(), path);
}

}  // namespace handeye::modbus
