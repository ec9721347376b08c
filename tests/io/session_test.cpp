#include "handeye/io/session.hpp"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <sys/stat.h>
#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <future>

#include "handeye/io/files.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

using namespace handeye;
using nlohmann::json;

namespace {

json minimal_session() {
  return json::parse(R"({
    "format": "handeye-session/1",
    "camera": {"image_size_px": [640, 480], "principal_point_px": [320, 240], "focal_length_px": 550},
    "mask": {"type": "dot_grid", "rows": 4, "cols": 5, "pitch_m": 0.02},
    "views": [
      {"base_T_flange": {"translation_m": [0.1, 0.2, 0.3], "quaternion_xyzw": [0, 0, 0, 1]},
       "points": [{"row": 0, "col": 0, "px": [100.5, 200.25]}, {"row": 3, "col": 4, "px": [300, 400]}]}
    ]
  })");
}

// Parses a mutated session and returns the error message (empty if it parsed).
std::string error_of(const json& j) {
  try {
    io::parse_session(j.dump(), "DIR/session.json");
  } catch (const io::InputError& e) {
    return e.what();
  }
  return {};
}

}  // namespace

TEST(Session, ParsesTheMinimalSession) {
  const io::Session s = io::parse_session(minimal_session().dump(), "DIR/session.json");
  EXPECT_EQ(s.image_width_px, 640);
  EXPECT_EQ(s.mask.rows, 4);
  EXPECT_EQ(s.mask.cols, 5);
  EXPECT_DOUBLE_EQ(s.mask.pitch_m, 0.02);
  EXPECT_FALSE(s.base_T_mask.has_value());
  ASSERT_EQ(s.views.size(), 1u);
  ASSERT_TRUE(s.views[0].points.has_value());
  EXPECT_EQ((*s.views[0].points)[1].col, 4);
  EXPECT_DOUBLE_EQ((*s.views[0].points)[0].px.y(), 200.25);
  EXPECT_DOUBLE_EQ(s.views[0].base_T_flange.translation().z(), 0.3);
}

TEST(Session, ReadsTheRealDataSet) {
  const io::Session s = io::load_session(std::string(HANDEYE_TESTDATA_DIR) + "/rct_10x10");
  EXPECT_EQ(s.views.size(), 15u);
  EXPECT_EQ(s.mask.type, core::MaskType::kModifiedCircleGrid);
  EXPECT_DOUBLE_EQ(s.mask.pitch_m, 0.0254);
  for (const auto& v : s.views) {
    EXPECT_FALSE(v.points.has_value());
    ASSERT_TRUE(v.image.has_value());
    EXPECT_TRUE(std::filesystem::exists(*v.image)) << v.image->string();
  }
}

TEST(Session, BadInputNamesFileAndJsonPath) {
  struct Case {
    std::function<void(json&)> mutate;
    std::string expected;  // substring of the message
  };
  const std::vector<Case> cases = {
      {[](json& j) { j["format"] = "handeye-session/9"; }, "DIR/session.json: format: unsupported format"},
      {[](json& j) { j.erase("camera"); }, "camera: missing"},
      {[](json& j) { j["camera"]["focal_length_px"] = -3; }, "camera.focal_length_px: must be in [64, 64000] px"},
      {[](json& j) { j["camera"]["principal_point_px"] = {1}; }, "camera.principal_point_px: expected an array of 2 numbers"},
      {[](json& j) { j["camera"]["image_size_px"] = {640.5, 480}; }, "camera.image_size_px"},
      {[](json& j) { j["mask"]["type"] = "checkerboard"; }, "mask.type: unknown mask type \"checkerboard\""},
      {[](json& j) { j["mask"]["rows"] = 1; }, "mask.rows: must be an integer in [2, 1000], got 1"},
      {[](json& j) { j["mask"]["pitch_m"] = "0.02"; }, "mask.pitch_m: expected a number, got the string"},
      {[](json& j) { j["mask"]["colour"] = 1; }, "mask.colour: unknown key"},
      {[](json& j) { j["views"] = json::array(); }, "views: no views"},
      {[](json& j) { j["views"][0]["base_T_flange"]["quaternion_xyzw"] = {0, 0, 0, 2}; },
       "views[0].base_T_flange.quaternion_xyzw: quaternion must have unit norm"},
      {[](json& j) { j["views"][0]["base_T_flange"]["translation_m"] = {0, 0}; },
       "views[0].base_T_flange.translation_m: expected an array of 3 numbers, got an array of 2"},
      {[](json& j) { j["views"][0]["points"][1]["row"] = 4; }, "views[0].points[1].row: row 4 is outside the mask"},
      {[](json& j) { j["views"][0]["points"][0]["px"] = {1, nullptr}; }, "views[0].points[0].px[1]: expected a number, got null"},
      {[](json& j) { j["views"][0].erase("points"); }, "views[0]: a view needs \"points\" or \"image\""},
      {[](json& j) { j["views"][0]["image"] = "/etc/passwd"; }, "views[0].image: must be relative"},
  };
  for (const auto& c : cases) {
    json j = minimal_session();
    c.mutate(j);
    const std::string msg = error_of(j);
    EXPECT_NE(msg.find(c.expected), std::string::npos) << "message: \"" << msg << "\" expected: " << c.expected;
  }
  try {
    io::parse_session("{ not json", "DIR/session.json");
    FAIL();
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("not valid JSON"), std::string::npos);
  }
}

TEST(Session, WriteThenReadRoundTrip) {
  io::Session s = io::parse_session(minimal_session().dump(), "DIR/session.json");
  s.base_T_mask = core::pose_from_translation_quaternion({1, 2, 3}, {0.5, 0.5, 0.5, 0.5});
  const io::Session back = io::parse_session(io::session_to_json(s), "DIR/session.json");
  ASSERT_TRUE(back.base_T_mask.has_value());
  EXPECT_LT((back.base_T_mask->matrix() - s.base_T_mask->matrix()).norm(), 1e-12);
  EXPECT_EQ(back.views[0].points->size(), 2u);
  EXPECT_DOUBLE_EQ((*back.views[0].points)[0].px.x(), 100.5);
}

TEST(Files, AtomicWriteReplacesAndLeavesNoTemporaries) {
  const auto dir = std::filesystem::temp_directory_path() / ("handeye_io_test_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  io::write_file_atomic(dir / "r.json", "first");
  io::write_file_atomic(dir / "r.json", "second");
  EXPECT_EQ(io::read_file(dir / "r.json"), "second");
  int entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    (void)e;
    ++entries;
  }
  EXPECT_EQ(entries, 1);
  // A target that cannot be replaced (a non-empty directory): error names it, nothing left over.
  std::filesystem::create_directories(dir / "busy" / "x");
  try {
    io::write_file_atomic(dir / "busy", "third");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("busy"), std::string::npos);
  }
  EXPECT_EQ(io::read_file(dir / "r.json"), "second");
  std::filesystem::remove_all(dir);
}

TEST(Session, NumberOverflowIsAnInputErrorNotACrash) {
  // Found by fuzz/fuzz_session: nlohmann throws out_of_range (not parse_error) for 1E999999.
  try {
    io::parse_session(R"({"format": "handeye-session/1", "camera": {"focal_length_px": 645.9E95102741197}})", "DIR/session.json");
    FAIL();
  } catch (const io::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("not valid JSON"), std::string::npos) << e.what();
  }
}

// Issue 12, class 8 (the reader's part): every number is range-checked where it is read, and the
// message names the file, the JSON path and the rule (a principal point of 1e308 failed deep in the
// solver naming neither; points far outside the image gave t_z = -6.9 m and no warning).
TEST(Session, EveryNumberIsRangeCheckedWithFileJsonPathAndRule) {
  struct Case {
    std::function<void(json&)> mutate;
    std::string expected;  // substring of the message
  };
  const std::vector<Case> cases = {
      {[](json& j) { j["camera"]["principal_point_px"] = {1e308, 240}; },
       "DIR/session.json: camera.principal_point_px: [1e+308, 240] is outside the image (640 x 480 px: u in [-0.5, 639.5]"},
      {[](json& j) { j["camera"]["principal_point_px"] = {320, -3}; }, "camera.principal_point_px: [320, -3] is outside the image"},
      {[](json& j) { j["camera"]["focal_length_px"] = 1e308; }, "camera.focal_length_px: must be in [64, 64000] px"},
      {[](json& j) { j["camera"]["focal_length_px"] = 3; }, "camera.focal_length_px: must be in [64, 64000] px (0.1 to 100 times the longer image side), got 3"},
      {[](json& j) { j["camera"]["image_size_px"] = {0, 480}; }, "camera.image_size_px: expected two integers [width, height] in [16, 100000], got [0, 480]"},
      {[](json& j) { j["camera"]["image_size_px"] = {1e9, 480}; }, "camera.image_size_px: expected two integers"},
      {[](json& j) { j["camera"]["pixel_size_m"] = {5.5, 5.5}; }, "camera.pixel_size_m: pixel sizes must be in [1e-07, 0.001] m, got [5.5, 5.5]"},
      {[](json& j) { j["camera"]["scale_factor_x"] = 40; }, "camera.scale_factor_x: must be in [0.5, 2]"},
      {[](json& j) { j["mask"]["pitch_m"] = 20; }, "mask.pitch_m: must be in [0.0001, 10] m, got 20"},
      {[](json& j) { j["mask"]["pitch_m"] = 1e-9; }, "mask.pitch_m: must be in [0.0001, 10] m"},
      {[](json& j) { j["mask"]["cols"] = 5000; }, "mask.cols: must be an integer in [2, 1000], got 5000"},
      // A unit slip: millimetres where metres belong.
      {[](json& j) { j["views"][0]["base_T_flange"]["translation_m"] = {450, 120, 300}; },
       "views[0].base_T_flange.translation_m: is 553.986 m from the origin: more than 100 m is no robot cell"},
      {[](json& j) { j["mask"]["base_T_mask"] = {{"translation_m", {0, 0, 1e300}}, {"quaternion_xyzw", {0, 0, 0, 1}}}; },
       "mask.base_T_mask.translation_m: is 1e+300 m from the origin"},
      {[](json& j) { j["flange_pose_sigma"] = {{"translation_m", 2}}; }, "flange_pose_sigma.translation_m: must be in [0, 0.1] m, got 2"},
      {[](json& j) { j["flange_pose_sigma"] = {{"rotation_deg", -1}}; }, "flange_pose_sigma.rotation_deg: must be in [0, 10] deg, got -1"},
      {[](json& j) { j["views"][0]["points"][1]["px"] = {5000, 200}; },
       "views[0].points[1].px: [5000, 200] is outside the image (640 x 480 px: a point must lie in u [-1.5, 640.5], v [-1.5, 480.5]"},
      {[](json& j) { j["views"][0]["points"][0]["px"] = {-2, 10}; }, "views[0].points[0].px: [-2, 10] is outside the image"},
      {[](json& j) { j["views"][0]["points"][1]["px"] = {100, 480.6}; }, "views[0].points[1].px: [100, 480.6] is outside the image"},
      {[](json& j) { j["views"][0]["points"][1]["col"] = 5; }, "views[0].points[1].col: col 5 is outside the mask (cols = 5)"},
      {[](json& j) { j["views"][0]["points"][1] = {{"row", 0}, {"col", 0}, {"px", {110, 210}}}; },
       "views[0].points[1]: row 0, col 0 is given twice in this view (first at points[0])"},
  };
  for (const auto& c : cases) {
    json j = minimal_session();
    c.mutate(j);
    const std::string msg = error_of(j);
    EXPECT_NE(msg.find(c.expected), std::string::npos) << "message: \"" << msg << "\" expected: " << c.expected;
  }
  // The edges themselves are inside: a point on the outer edge of a corner pixel plus the margin, the
  // principal point on a pixel edge, a focal length at either bound.
  json j = minimal_session();
  j["views"][0]["points"][0]["px"] = {-1.5, 480.5};
  j["camera"]["principal_point_px"] = {-0.5, 479.5};
  j["camera"]["focal_length_px"] = 64;
  EXPECT_EQ(error_of(j), "");
  j["camera"]["focal_length_px"] = 64000;
  EXPECT_EQ(error_of(j), "");
}

namespace {
std::filesystem::path fresh_dir(const std::string& name) {
  const auto d = std::filesystem::temp_directory_path() / ("handeye_session_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

// load_session on another thread, bounded: a reader that blocks (a FIFO opened for reading waits for
// a writer) is unblocked by opening the FIFO for writing, and reported.
std::string load_error_bounded(const std::filesystem::path& dir, const std::filesystem::path& fifo, io::InputError::Kind* kind) {
  auto f = std::async(std::launch::async, [&]() -> std::pair<std::string, io::InputError::Kind> {
    try {
      io::load_session(dir);
    } catch (const io::InputError& e) {
      return {e.what(), e.kind()};
    }
    return {"", io::InputError::Kind::kMalformed};
  });
  if (f.wait_for(std::chrono::seconds(5)) != std::future_status::ready) {
    const int w = ::open(fifo.c_str(), O_WRONLY | O_NONBLOCK);  // lets the blocked open return
    if (w >= 0) ::close(w);
    (void)f.get();
    return "BLOCKED on " + fifo.string();
  }
  const auto [msg, k] = f.get();
  if (kind != nullptr) *kind = k;
  return msg;
}
}  // namespace

// Only regular files are read: a FIFO (or a device, or a directory) named as the session file or as
// a view's image is refused by name, without blocking (an image path naming a FIFO hung solve for ever).
TEST(Session, OnlyRegularFilesAreReadAndAFifoNeverBlocks) {
  const auto dir = fresh_dir("fifo");
  // The session file itself a FIFO.
  ASSERT_EQ(::mkfifo((dir / "session.json").c_str(), 0600), 0);
  io::InputError::Kind kind = io::InputError::Kind::kMalformed;
  std::string msg = load_error_bounded(dir, dir / "session.json", &kind);
  EXPECT_NE(msg.find("session.json: (top level): is a FIFO, not a regular file"), std::string::npos) << msg;
  EXPECT_EQ(kind, io::InputError::Kind::kUnreadable);
  std::filesystem::remove(dir / "session.json");

  // A view's image a FIFO, another a directory.
  json j = minimal_session();
  j["views"][0].erase("points");
  j["views"][0]["image"] = "images/0.png";
  j["views"].push_back(j["views"][0]);
  j["views"][1]["image"] = "images/1.png";
  io::write_file_atomic(dir / "session.json", j.dump());
  std::filesystem::create_directories(dir / "images");
  ASSERT_EQ(::mkfifo((dir / "images" / "0.png").c_str(), 0600), 0);
  std::filesystem::create_directories(dir / "images" / "1.png");
  msg = load_error_bounded(dir, dir / "images" / "0.png", &kind);
  EXPECT_NE(msg.find("session.json: views[0].image: " + (dir / "images" / "0.png").string() + " is a FIFO, not a regular file"),
            std::string::npos)
      << msg;
  EXPECT_EQ(kind, io::InputError::Kind::kUnreadable);
  std::filesystem::remove(dir / "images" / "0.png");
  io::write_file_atomic(dir / "images" / "0.png", "not checked here: a regular file");
  msg = load_error_bounded(dir, dir / "images" / "1.png", &kind);
  EXPECT_NE(msg.find("views[1].image: " + (dir / "images" / "1.png").string() + " is a directory, not a regular file"),
            std::string::npos)
      << msg;
  // A device named as an image, through a symbolic link.
  std::filesystem::remove(dir / "images" / "1.png");
  std::filesystem::create_symlink("/dev/null", dir / "images" / "1.png");
  msg = load_error_bounded(dir, dir / "images" / "1.png", &kind);
  EXPECT_NE(msg.find("views[1].image: " + (dir / "images" / "1.png").string() + " is a character device"), std::string::npos) << msg;
  // Regular files (and a missing image, left to the detector) load.
  std::filesystem::remove(dir / "images" / "1.png");
  EXPECT_EQ(load_error_bounded(dir, dir / "images" / "1.png", nullptr), "");
  // The session path a directory without session.json, and a missing file: unreadable.
  std::filesystem::remove(dir / "session.json");
  msg = load_error_bounded(dir, dir / "session.json", &kind);
  EXPECT_NE(msg.find("cannot be opened"), std::string::npos) << msg;
  EXPECT_EQ(kind, io::InputError::Kind::kUnreadable);
  std::filesystem::remove_all(dir);
}
