// The camera interface's back-ends that need no network: files, V4L2 (format choice, errors, and
// a real device when one exists), and the GigE driver's refusal of anything but an address.
#include "handeye/camera/camera.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>

namespace hc = handeye::camera;
namespace fs = std::filesystem;
using std::chrono::milliseconds;

namespace {
const fs::path kImages = fs::path(HANDEYE_TESTDATA_DIR) / "rct_10x10" / "images";

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const hc::CameraError& e) {
    return e.what();
  }
  return "(no CameraError)";
}
}  // namespace

TEST(NaturalOrder, DigitRunsCompareAsNumbers) {
  EXPECT_TRUE(hc::natural_less("2.png", "10.png"));
  EXPECT_FALSE(hc::natural_less("10.png", "2.png"));
  EXPECT_TRUE(hc::natural_less("frame_9.png", "frame_10.png"));
  EXPECT_TRUE(hc::natural_less("a.png", "b.png"));
  EXPECT_TRUE(hc::natural_less("img1.png", "img01a.png"));
  EXPECT_FALSE(hc::natural_less("x", "x"));
}

TEST(FileCamera, ReplaysTheDirectoryInNaturalOrderThenStops) {
  auto cam = hc::open_file_camera(kImages);
  EXPECT_EQ(cam->device(), "files:" + kImages.string());
  EXPECT_FALSE(cam->has_exposure());
  const std::int64_t start = hc::system_now_ns();
  std::vector<std::int64_t> stamps;
  for (int i = 0; i < 15; ++i) {
    const auto image = cam->grab(0, milliseconds(100));
    EXPECT_EQ(image.width, 640);
    EXPECT_EQ(image.height, 480);
    stamps.push_back(image.timestamp_ns);
  }
  EXPECT_GE(stamps.front(), start);
  EXPECT_TRUE(std::is_sorted(stamps.begin(), stamps.end()));
  const std::string msg = message_of([&] { (void)cam->grab(0, milliseconds(10)); });
  EXPECT_NE(msg.find("files:"), std::string::npos) << msg;
  EXPECT_NE(msg.find("no more images"), std::string::npos) << msg;
  EXPECT_NE(message_of([&] { cam->set_exposure_us(1000.0); }).find("not supported"),
            std::string::npos);
}

TEST(FileCamera, FrameOrderMatchesNamesAndLoops) {
  // Frames 0, 1, 2 ... 14: the second frame is 1.png, not 10.png.
  hc::FileCameraOptions options;
  options.loop = true;
  auto cam = hc::open_file_camera(kImages, options);
  const auto first = cam->grab(0, milliseconds(100));
  const auto second = cam->grab(0, milliseconds(100));
  const auto expected_second = handeye::vision::load_image(kImages / "1.png");
  EXPECT_EQ(second.pixels, expected_second.pixels);
  for (int i = 2; i < 15; ++i) (void)cam->grab(0, milliseconds(100));
  const auto again = cam->grab(0, milliseconds(100));
  EXPECT_EQ(again.pixels, first.pixels);
}

TEST(FileCamera, WaitsForTheRequestedExposureTimeWithinTheTimeout) {
  auto cam = hc::open_file_camera(kImages);
  const std::int64_t not_before = hc::system_now_ns() + 30'000'000;  // 30 ms ahead
  const auto image = cam->grab(not_before, milliseconds(500));
  EXPECT_GE(image.timestamp_ns, not_before);
  const std::string msg =
      message_of([&] { (void)cam->grab(hc::system_now_ns() + 5'000'000'000, milliseconds(20)); });
  EXPECT_NE(msg.find("timeout of 20 ms"), std::string::npos) << msg;
}

TEST(FileCamera, ErrorsNameTheDirectory) {
  const std::string missing = message_of([] { (void)hc::open_file_camera("/nonexistent/cam"); });
  EXPECT_NE(missing.find("files:/nonexistent/cam"), std::string::npos) << missing;
  const fs::path empty = fs::temp_directory_path() / "handeye_camera_test_empty";
  fs::create_directories(empty);
  std::ofstream(empty / "notes.txt") << "not an image\n";
  const std::string none = message_of([&] { (void)hc::open_file_camera(empty); });
  EXPECT_NE(none.find("no images"), std::string::npos) << none;
  fs::remove_all(empty);
}

TEST(FileCamera, UnreadableFrameNamesTheFile) {
  const fs::path dir = fs::temp_directory_path() / "handeye_camera_test_bad";
  fs::create_directories(dir);
  std::ofstream(dir / "0.png") << "this is not a PNG";
  auto cam = hc::open_file_camera(dir);
  const std::string msg = message_of([&] { (void)cam->grab(0, milliseconds(100)); });
  EXPECT_NE(msg.find("0.png"), std::string::npos) << msg;
  EXPECT_NE(msg.find("frame 0"), std::string::npos) << msg;
  fs::remove_all(dir);
}

TEST(V4l2, FormatChoicePrefersMonoThenPackedYuv) {
  const auto grey = hc::fourcc('G', 'R', 'E', 'Y');
  const auto yuyv = hc::fourcc('Y', 'U', 'Y', 'V');
  const auto uyvy = hc::fourcc('U', 'Y', 'V', 'Y');
  const auto mjpg = hc::fourcc('M', 'J', 'P', 'G');
  const auto rgb3 = hc::fourcc('R', 'G', 'B', '3');
  EXPECT_EQ(hc::choose_v4l2_format({mjpg, yuyv, grey}), grey);
  EXPECT_EQ(hc::choose_v4l2_format({mjpg, uyvy, yuyv}), yuyv);
  EXPECT_EQ(hc::choose_v4l2_format({uyvy, mjpg}), uyvy);
  EXPECT_EQ(hc::choose_v4l2_format({mjpg, rgb3}), std::nullopt);
  EXPECT_EQ(hc::choose_v4l2_format({}), std::nullopt);
  // Golden value: 'Y' 'U' 'Y' 'V' little-endian is V4L2_PIX_FMT_YUYV = 0x56595559.
  EXPECT_EQ(yuyv, 0x56595559u);
  EXPECT_EQ(hc::fourcc_name(mjpg), "MJPG");
}

TEST(V4l2, MissingDeviceErrorNamesIt) {
  const std::string msg = message_of([] { (void)hc::open_v4l2_camera("/dev/video-handeye-none"); });
  EXPECT_NE(msg.find("v4l2:/dev/video-handeye-none"), std::string::npos) << msg;
  EXPECT_NE(msg.find("cannot open"), std::string::npos) << msg;
  const std::string not_v4l2 = message_of([] { (void)hc::open_v4l2_camera("/dev/null"); });
  EXPECT_NE(not_v4l2.find("v4l2:/dev/null"), std::string::npos) << not_v4l2;
}

TEST(V4l2, GrabsFromARealDevice) {
  if (!fs::exists("/dev/video0")) {
    GTEST_SKIP() << "no V4L2 device at /dev/video0 on this machine: connect a camera (GREY, "
                    "YUYV or UYVY) to run this test";
  }
  auto cam = hc::open_v4l2_camera("/dev/video0");
  const std::int64_t start = hc::system_now_ns();
  const auto image = cam->grab(start, milliseconds(3000));
  EXPECT_GT(image.width, 0);
  EXPECT_GE(image.timestamp_ns, start);
}

TEST(GigE, OnlyAnAddressIsAccepted) {
  for (const char* name : {"", "Aravis-Fake-GV01", "camera.local", "127.0.0"}) {
    const std::string msg = message_of([&] { (void)hc::open_gige_camera(name); });
    EXPECT_NE(msg.find("not an IPv4 address"), std::string::npos) << name << ": " << msg;
    EXPECT_NE(msg.find(std::string("gige:") + name), std::string::npos) << msg;
  }
}
