// PiPER CAN codec: golden frames written by hand, candump log format, error frames, the
// one-cycle feedback assembler, and the DBC file kept equal to the codec.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <regex>
#include <sstream>

#include "handeye/can/piper_codec.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

using namespace handeye;
using namespace handeye::can;
using Clock = std::chrono::steady_clock;

namespace {

const PiperPreset kP;

core::Pose golden_pose() {
  const double d = M_PI / 180.0;
  return core::make_pose(core::euler_to_matrix({179.5 * d, -10.25 * d, 45.0 * d}, core::kFixedXYZ),
                         {0.123456, -0.05, 0.3});
}

CanFrame parse(const std::string& s) { return parse_candump_line("(0.0) can0 " + s).frame; }

}  // namespace

TEST(PiperCodec, GoldenPoseFrames) {
  // X 123456 um = 0x0001E240, Y -50000 = 0xFFFF3CB0, Z 300000 = 0x000493E0,
  // RX 179500 mdeg = 0x0002BD2C, RY -10250 = 0xFFFFD7F6, RZ 45000 = 0x0000AFC8; big-endian.
  const auto f = encode_pose(golden_pose(), 0x2A2, 0x2A3, 0x2A4, kP);
  EXPECT_EQ(to_candump(f[0]), "2A2#0001E240FFFF3CB0");
  EXPECT_EQ(to_candump(f[1]), "2A3#000493E00002BD2C");
  EXPECT_EQ(to_candump(f[2]), "2A4#FFFFD7F60000AFC8");
  const core::Pose back = decode_pose(parse("2A2#0001E240FFFF3CB0"), parse("2A3#000493E00002BD2C"),
                                      parse("2A4#FFFFD7F60000AFC8"), 0x2A2, 0x2A3, 0x2A4, kP);
  EXPECT_LT(core::translation_error_m(back, golden_pose()), 1e-12);
  EXPECT_LT(core::rotation_error_deg(back, golden_pose()), 1e-9);
  // Target frames carry the same layout on 0x152-0x154.
  const auto t = encode_pose(golden_pose(), kP.target_xy_id, kP.target_zrx_id, kP.target_ryrz_id, kP);
  EXPECT_EQ(to_candump(t[0]), "152#0001E240FFFF3CB0");
  EXPECT_EQ(to_candump(t[2]), "154#FFFFD7F60000AFC8");
}

TEST(PiperCodec, GoldenStatusAndCommandFrames) {
  PiperStatus s;
  s.ctrl_mode = 0x01;
  s.motion_status = 0x01;
  s.err_code = 0x1234;
  EXPECT_EQ(to_candump(encode_status(s, kP)), "2A1#0100000001001234");
  const PiperStatus d = decode_status(parse("2A1#0107000000000002"), kP);
  EXPECT_EQ(d.arm_status, 0x07);
  EXPECT_EQ(d.err_code, 0x0002);
  EXPECT_EQ(arm_status_text(d.arm_status), "collision");
  EXPECT_EQ(speed_percent(0.05, kP), 25);  // of full_speed 0.2 m/s
  EXPECT_EQ(to_candump(encode_motion_mode(25, kP)), "151#0102190000000000");
  EXPECT_EQ(to_candump(encode_estop(true, kP)), "150#0100000000000000");
  EXPECT_EQ(to_candump(encode_estop(false, kP)), "150#0200000000000000");
  EXPECT_EQ(speed_percent(1.0, kP), 100);
  EXPECT_EQ(speed_percent(0.0001, kP), 1);
}

TEST(PiperCodec, WrongFramesAreNamed) {
  try {
    decode_status(parse("2A1#010000000000"), kP);
    FAIL();
  } catch (const CanCodecError& e) {
    EXPECT_NE(std::string(e.what()).find("0x2A1: DLC 6"), std::string::npos) << e.what();
  }
  try {
    decode_pose(parse("2A2#0001E240FFFF3CB0"), parse("2A4#000493E00002BD2C"), parse("2A4#FFFFD7F60000AFC8"),
                0x2A2, 0x2A3, 0x2A4, kP);
    FAIL();
  } catch (const CanCodecError& e) {
    EXPECT_NE(std::string(e.what()).find("expected frame 0x2A3"), std::string::npos) << e.what();
  }
  core::Pose far = golden_pose();
  far.translation().x() = 3000.0;  // 3e9 um does not fit int32
  EXPECT_THROW(encode_pose(far, 0x2A2, 0x2A3, 0x2A4, kP), CanCodecError);
}

TEST(Candump, ParsesAndFormatsLogLines) {
  const std::string line = "(1436509052.249713) vcan0 2A2#0000000100000002";
  const CandumpRecord r = parse_candump_line(line);
  EXPECT_DOUBLE_EQ(r.time_s, 1436509052.249713);
  EXPECT_EQ(r.interface, "vcan0");
  EXPECT_EQ(r.frame.id, 0x2A2u);
  EXPECT_EQ(r.frame.dlc, 8);
  EXPECT_EQ(get_be32(r.frame, 0), 1);
  EXPECT_EQ(get_be32(r.frame, 4), 2);
  EXPECT_EQ(format_candump_line(r), line);
  const CanFrame ext = parse("12345678#11");
  EXPECT_TRUE(ext.extended);
  EXPECT_EQ(ext.id, 0x12345678u);
  EXPECT_EQ(to_candump(ext), "12345678#11");
  const CanFrame rtr = parse("123#R");
  EXPECT_TRUE(rtr.rtr);
  EXPECT_EQ(to_candump(rtr), "123#R");
  const CanFrame err = parse("20000040#0000000000000000");
  EXPECT_TRUE(err.error);
  EXPECT_EQ(err.id, kErrBusOff);
  EXPECT_EQ(error_frame_text(err), "bus-off");
  EXPECT_EQ(to_candump(err), "20000040#0000000000000000");
  for (const char* bad : {"", "(1.0) can0", "1.0 can0 123#00", "(x) can0 123#00", "(1.0) can0 12#00",
                          "(1.0) can0 123#0", "(1.0) can0 123#GG", "(1.0) can0 123-00"}) {
    try {
      parse_candump_line(bad);
      ADD_FAILURE() << "accepted: " << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("\"") + bad + "\""), std::string::npos) << e.what();
    }
  }
}

TEST(FeedbackAssembler, OnlyWholeCyclesMakeAPose) {
  const auto f = encode_pose(golden_pose(), 0x2A2, 0x2A3, 0x2A4, kP);
  FeedbackAssembler a(kP);
  const auto t0 = Clock::now();
  std::string problem;
  EXPECT_FALSE(a.add(f[0], t0, &problem));
  EXPECT_FALSE(a.add(f[1], t0 + std::chrono::microseconds(200), &problem));
  auto pose = a.add(f[2], t0 + std::chrono::microseconds(400), &problem);
  ASSERT_TRUE(pose.has_value());
  EXPECT_TRUE(problem.empty()) << problem;
  EXPECT_LT(core::translation_error_m(*pose, golden_pose()), 1e-12);

  // Missing 0x2A3: no pose, the problem names it.
  problem.clear();
  EXPECT_FALSE(a.add(f[0], t0, &problem));
  EXPECT_FALSE(a.add(f[2], t0 + std::chrono::microseconds(300), &problem));
  EXPECT_NE(problem.find("no 0x2A3 before it"), std::string::npos) << problem;

  // A new cycle starts before the old one finished.
  problem.clear();
  a.add(f[0], t0, &problem);
  a.add(f[1], t0, &problem);
  a.add(f[0], t0 + std::chrono::milliseconds(1), &problem);
  EXPECT_NE(problem.find("frame 0x2A4 missing before the next 0x2A2"), std::string::npos) << problem;

  // Late frame (outside the 5 ms window).
  problem.clear();
  FeedbackAssembler b(kP);
  b.add(f[0], t0, &problem);
  b.add(f[1], t0 + std::chrono::milliseconds(1), &problem);
  EXPECT_FALSE(b.add(f[2], t0 + std::chrono::milliseconds(6), &problem));
  EXPECT_NE(problem.find("late"), std::string::npos) << problem;

  // Two cycles interleaved never mix.
  core::Pose other = golden_pose();
  other.translation().x() += 0.01;
  const auto g = encode_pose(other, 0x2A2, 0x2A3, 0x2A4, kP);
  FeedbackAssembler c(kP);
  c.add(f[0], t0, nullptr);
  c.add(f[1], t0, nullptr);
  c.add(g[0], t0, nullptr);
  EXPECT_FALSE(c.add(f[2], t0, nullptr));  // 0x2A4 of cycle 1 after 0x2A2 of cycle 2
  // Error frames and wrong DLC are not pose data.
  CanFrame shortf = f[0];
  shortf.dlc = 4;
  problem.clear();
  EXPECT_FALSE(c.add(shortf, t0, &problem));
  EXPECT_NE(problem.find("DLC 4"), std::string::npos) << problem;
}

TEST(Candump, RecordedTrafficReplaysToTheSamePoses) {
  std::vector<std::string> log;
  std::vector<core::Pose> sent;
  for (int i = 0; i < 5; ++i) {
    core::Pose p = golden_pose();
    p.translation().z() += 0.001 * i;
    sent.push_back(p);
    const auto f = encode_pose(p, 0x2A2, 0x2A3, 0x2A4, kP);
    for (int k = 0; k < 3; ++k) log.push_back(format_candump_line({100.0 + 0.01 * i + 0.0002 * k, "can0", f[k]}));
  }
  FeedbackAssembler a(kP);
  const auto t0 = Clock::now();
  double first = -1;
  std::vector<core::Pose> replayed;
  for (const auto& line : log) {
    const auto r = parse_candump_line(line);
    if (first < 0) first = r.time_s;
    const auto t = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(r.time_s - first));
    if (auto p = a.add(r.frame, t, nullptr)) replayed.push_back(*p);
  }
  ASSERT_EQ(replayed.size(), sent.size());
  for (std::size_t i = 0; i < sent.size(); ++i) EXPECT_LT(core::translation_error_m(replayed[i], sent[i]), 1e-9);
}

// ---- the DBC file ----
namespace {
struct DbcSignal {
  std::string name;
  int start = 0, length = 0;
  bool big_endian = true, is_signed = false;
  double factor = 1, offset = 0;
  std::string unit;
};
struct DbcMessage {
  std::uint32_t id = 0;
  std::string name;
  int dlc = 0;
  std::vector<DbcSignal> signals;
};

std::map<std::uint32_t, DbcMessage> load_dbc(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  std::map<std::uint32_t, DbcMessage> out;
  const std::regex bo(R"(^BO_ (\d+) (\w+): (\d+) (\w+))");
  const std::regex sg(R"re(^\s+SG_ (\w+) : (\d+)\|(\d+)@([01])([+-]) \(([-\d.eE]+),([-\d.eE]+)\) \[[^\]]*\] "([^"]*)")re");
  std::string line;
  DbcMessage* cur = nullptr;
  std::smatch m;
  while (std::getline(in, line)) {
    if (std::regex_search(line, m, bo)) {
      DbcMessage msg;
      msg.id = static_cast<std::uint32_t>(std::stoul(m[1]));
      msg.name = m[2];
      msg.dlc = std::stoi(m[3]);
      cur = &(out[msg.id] = msg);
    } else if (std::regex_search(line, m, sg)) {
      EXPECT_NE(cur, nullptr) << line;
      if (cur == nullptr) continue;
      DbcSignal s;
      s.name = m[1];
      s.start = std::stoi(m[2]);
      s.length = std::stoi(m[3]);
      s.big_endian = m[4] == "0";
      s.is_signed = m[5] == "-";
      s.factor = std::stod(m[6]);
      s.offset = std::stod(m[7]);
      s.unit = m[8];
      cur->signals.push_back(s);
    }
  }
  return out;
}

// Motorola (big-endian) extraction as DBC defines it: start = the MSB's bit, then down, wrapping
// to bit 7 of the next byte.
double dbc_value(const CanFrame& f, const DbcSignal& s) {
  std::uint64_t raw = 0;
  int pos = s.start;
  for (int i = 0; i < s.length; ++i) {
    const int byte = pos / 8, bit = pos % 8;
    raw = raw << 1 | ((f.data[static_cast<std::size_t>(byte)] >> bit) & 1u);
    pos = bit == 0 ? (byte + 1) * 8 + 7 : pos - 1;
  }
  double v = static_cast<double>(raw);
  if (s.is_signed && (raw >> (s.length - 1) & 1u)) v -= static_cast<double>(std::uint64_t{1} << s.length);
  return v * s.factor + s.offset;
}

const DbcSignal& sig(const DbcMessage& m, const std::string& name) {
  for (const auto& s : m.signals) {
    if (s.name == name) return s;
  }
  ADD_FAILURE() << "DBC message " << m.name << " has no signal " << name;
  static DbcSignal none;
  return none;
}
}  // namespace

TEST(PiperDbc, DescribesExactlyTheCodecsFrames) {
  const auto dbc = load_dbc(std::string(HANDEYE_SOURCE_DIR) + "/drivers/can/piper_handeye.dbc");
  const std::vector<std::uint32_t> ids = {kP.status_id,   kP.pose_xy_id,      kP.pose_zrx_id,
                                          kP.pose_ryrz_id, kP.estop_id,       kP.motion_mode_id,
                                          kP.target_xy_id, kP.target_zrx_id,  kP.target_ryrz_id};
  ASSERT_EQ(dbc.size(), ids.size());
  for (auto id : ids) {
    ASSERT_TRUE(dbc.count(id)) << "DBC lacks frame " << id;
    EXPECT_EQ(dbc.at(id).dlc, 8);
    for (const auto& s : dbc.at(id).signals) EXPECT_TRUE(s.big_endian) << s.name;
  }
  // Pose and target frames: decode the codec's bytes with the DBC's signals.
  const core::Pose p = golden_pose();
  const Eigen::Vector3d a = core::matrix_to_euler(p.linear(), kP.euler) * 180.0 / M_PI;
  for (const auto& [xy, zrx, ryrz] : {std::tuple{kP.pose_xy_id, kP.pose_zrx_id, kP.pose_ryrz_id},
                                      std::tuple{kP.target_xy_id, kP.target_zrx_id, kP.target_ryrz_id}}) {
    const auto f = encode_pose(p, xy, zrx, ryrz, kP);
    EXPECT_NEAR(dbc_value(f[0], sig(dbc.at(xy), "X")), p.translation().x() * 1000.0, 5e-4);
    EXPECT_NEAR(dbc_value(f[0], sig(dbc.at(xy), "Y")), p.translation().y() * 1000.0, 5e-4);
    EXPECT_NEAR(dbc_value(f[1], sig(dbc.at(zrx), "Z")), p.translation().z() * 1000.0, 5e-4);
    EXPECT_NEAR(dbc_value(f[1], sig(dbc.at(zrx), "RX")), a[0], 5e-4);
    EXPECT_NEAR(dbc_value(f[2], sig(dbc.at(ryrz), "RY")), a[1], 5e-4);
    EXPECT_NEAR(dbc_value(f[2], sig(dbc.at(ryrz), "RZ")), a[2], 5e-4);
    EXPECT_EQ(sig(dbc.at(xy), "X").unit, "mm");
    EXPECT_EQ(sig(dbc.at(zrx), "RX").unit, "deg");
    EXPECT_TRUE(sig(dbc.at(xy), "X").is_signed);
    EXPECT_DOUBLE_EQ(sig(dbc.at(xy), "X").factor * 1e-3, kP.position_m_per_count);
    EXPECT_NEAR(sig(dbc.at(zrx), "RX").factor * M_PI / 180.0, kP.angle_rad_per_count, 1e-15);
  }
  PiperStatus s;
  s.ctrl_mode = 0x01;
  s.arm_status = 0x07;
  s.motion_status = 0x01;
  s.trajectory_num = 9;
  s.err_code = 0xBEEF;
  const CanFrame sf = encode_status(s, kP);
  const auto& st = dbc.at(kP.status_id);
  EXPECT_EQ(dbc_value(sf, sig(st, "ctrl_mode")), 1);
  EXPECT_EQ(dbc_value(sf, sig(st, "arm_status")), 7);
  EXPECT_EQ(dbc_value(sf, sig(st, "motion_status")), 1);
  EXPECT_EQ(dbc_value(sf, sig(st, "trajectory_num")), 9);
  EXPECT_EQ(dbc_value(sf, sig(st, "err_code")), 0xBEEF);
  const CanFrame mm = encode_motion_mode(37, kP);
  EXPECT_EQ(dbc_value(mm, sig(dbc.at(kP.motion_mode_id), "ctrl_mode")), 1);
  EXPECT_EQ(dbc_value(mm, sig(dbc.at(kP.motion_mode_id), "move_mode")), kP.move_mode);
  EXPECT_EQ(dbc_value(mm, sig(dbc.at(kP.motion_mode_id), "speed_percent")), 37);
  EXPECT_EQ(dbc_value(encode_estop(true, kP), sig(dbc.at(kP.estop_id), "emergency_stop")), 1);
  EXPECT_EQ(dbc_value(encode_estop(false, kP), sig(dbc.at(kP.estop_id), "emergency_stop")), 2);
}
