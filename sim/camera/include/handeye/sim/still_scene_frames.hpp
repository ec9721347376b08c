// Frames of a simulated camera whose scene is prepared while it stands still.
//
// A real camera's frame costs its exposure and readout; the simulator's costs a render (tens of
// milliseconds at 1024 x 768 with supersampled edges). So that the render does not stand in for a
// delay no camera has, this prepares the image of the scene where it will rest (the robot's
// commanded pose once its move is over) on a thread of its own, while the robot settles and the
// client waits. A frame is asked for with the scene's pose at that moment: the prepared image is
// handed over only if it was rendered at that pose (within `Tolerance`, far below what an image
// can show); otherwise the frame is rendered there and then. Either way the image shows the scene
// as it is when the frame is taken; no image is handed over twice (each has its own noise seed).
// After an image was handed over, the same rest gets another only once it has held for
// `repeat_after` since (a client that moves on right after its frame, as the calibration does,
// leaves nothing rendering ahead for a frame nobody will ask for; one that stays, like an operator
// grabbing again, gets its next frame prepared too).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>

#include "handeye/core/pose.hpp"
#include "handeye/vision/image.hpp"

namespace handeye::sim {

class StillSceneFrames {
 public:
  /// The pose the image depends on (e.g. camera_T_mask) as it is now.
  using PoseNow = std::function<core::Pose()>;
  /// Where that pose will rest: a value once nothing moves it any more (it may still converge to
  /// it), std::nullopt while it is being moved.
  using PoseAtRest = std::function<std::optional<core::Pose>()>;
  /// Renders the image at a pose with a noise seed. Called from this object's thread and from the
  /// thread that asks for frames, possibly at the same time.
  using Render = std::function<vision::Image(const core::Pose&, std::uint64_t seed)>;

  /// Two poses within both bounds give the same image to within 1e-4 px for a focal length up to
  /// 10,000 px and anything at least 0.1 m in front of the camera (f * dt / z and f * dθ).
  struct Tolerance {
    double translation_m = 1e-9;
    double rotation_rad = 1e-9;
  };

  struct Stats {
    std::uint64_t prepared = 0;         ///< images rendered ahead
    std::uint64_t handed_prepared = 0;  ///< frames served from a prepared image
    std::uint64_t rendered_on_demand = 0;  ///< frames rendered when asked (no prepared image matched)
    std::uint64_t discarded = 0;        ///< prepared images thrown away (the scene moved on)
  };

  /// Starts the preparing thread; it looks at `at_rest` every `poll` and stops in the destructor.
  /// Seeds are first_seed, first_seed + 1, ... in the order renders start.
  StillSceneFrames(PoseNow now, PoseAtRest at_rest, Render render, std::uint64_t first_seed,
                   Tolerance tolerance, std::chrono::milliseconds poll = std::chrono::milliseconds(2),
                   std::chrono::milliseconds repeat_after = std::chrono::milliseconds(50));
  StillSceneFrames(PoseNow now, PoseAtRest at_rest, Render render, std::uint64_t first_seed)
      : StillSceneFrames(std::move(now), std::move(at_rest), std::move(render), first_seed, Tolerance{}) {}
  ~StillSceneFrames();
  StillSceneFrames(const StillSceneFrames&) = delete;
  StillSceneFrames& operator=(const StillSceneFrames&) = delete;

  /// The image of the scene at now(): the prepared one if it was rendered at this pose (waiting for
  /// a preparation of this pose under way), else one rendered now. Exceptions of the renderer
  /// propagate.
  vision::Image frame();

  [[nodiscard]] Stats stats() const;

  /// Whether two poses are the same for the image, under `tolerance`.
  [[nodiscard]] static bool same_view(const core::Pose& a, const core::Pose& b, const Tolerance& tolerance);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace handeye::sim
