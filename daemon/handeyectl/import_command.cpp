#include "import_command.hpp"

#include <ostream>

#include "handeye/cli/import.hpp"

namespace handeye::ctl {

namespace importer = cli::importer;

struct ImportCommand::Options {
  cli::ImportArgs args;
  std::string format, source, directory, camera, images;
  std::vector<double> principal_point, flange_sigma;
  std::vector<int> image_size;
  double focal_length_px = 0.0;
  std::string quaternion_order, euler, angle_units, units, matrix_layout, setup;
  bool inverse = false, not_inverse = false, reference_images = false;
  double max_residual_mm = 20.0;
};

ImportCommand::ImportCommand(CLI::App& app) : options_(std::make_unique<Options>()) {
  Options& o = *options_;
  command_ = app.add_subcommand("import", "Write DIR/session.json from another tool's hand-eye samples, detecting their pose convention");
  CLI::App* c = command_;
  c->add_option("FORMAT", o.format, "opencv, matrices, csv, easy_handeye2, moveit or visp")
      ->required()
      ->check(CLI::IsMember({"opencv", "matrices", "csv", "easy_handeye2", "moveit", "visp"}));
  c->add_option("SRC", o.source, "The samples: a file (opencv, csv, easy_handeye2, moveit) or a directory (matrices, visp)")->required();
  c->add_option("DIR", o.directory, "Output directory (session.json, images-STAMP/)")->required();
  c->add_option("--mask", o.args.mask_type, "dot_grid, modified_circle_grid or chessboard");
  c->add_option("--rows", o.args.rows, "Mask points per column")->required();
  c->add_option("--cols", o.args.cols, "Mask points per row")->required();
  c->add_option("--pitch", o.args.pitch_m, "Mask point spacing (m)")->required();
  c->add_option("--camera", o.camera, "OpenCV calibration file (camera_matrix, distortion_coefficients, image_width, image_height)");
  c->add_option("--focal-length-px", o.focal_length_px, "Focal length (px)")->check(CLI::PositiveNumber);
  c->add_option("--principal-point-px", o.principal_point, "cx cy (px)")->expected(2);
  c->add_option("--image-size-px", o.image_size, "width height (px)")->expected(2)->check(CLI::Range(1, 100000));
  c->add_option("--images", o.images, "csv without an image column: the images, paired with the lines in name order");
  c->add_option("--quaternion-order", o.quaternion_order, "xyzw or wxyz")->check(CLI::IsMember({"xyzw", "wxyz"}));
  c->add_option("--euler", o.euler, "rotvec, or an Euler convention: ZYX or Z'Y'X' (intrinsic), XYZ-fixed or xyz (extrinsic)");
  c->add_option("--angle-units", o.angle_units, "rad or deg")->check(CLI::IsMember({"rad", "deg"}));
  c->add_option("--units", o.units, "Robot translations in m or mm")->check(CLI::IsMember({"m", "mm"}));
  c->add_option("--matrix-layout", o.matrix_layout, "9 rotation numbers written by rows or columns")->check(CLI::IsMember({"rows", "columns"}));
  c->add_option("--setup", o.setup, "eye_in_hand (camera on the flange) or eye_to_hand (camera fixed in the cell, mask on the flange); "
                                     "default: what the format states, else eye_in_hand")
      ->check(CLI::IsMember({"eye_in_hand", "eye_to_hand"}));
  auto* inv = c->add_flag("--inverse-poses", o.inverse, "The robot poses are flange_T_base");
  auto* ninv = c->add_flag("--no-inverse-poses", o.not_inverse, "The robot poses are base_T_flange");
  inv->excludes(ninv);
  c->add_option("--min-margin", o.args.detection.min_margin, "Next best convention / best, at least (default 3)")->check(CLI::PositiveNumber);
  c->add_option("--max-residual-mm", o.max_residual_mm, "The best convention may leave at most this at the mask (default 20)")
      ->check(CLI::PositiveNumber);
  c->add_option("--flange-pose-sigma", o.flange_sigma, "The robot's pose noise per axis: translation (mm) rotation (deg), written as flange_pose_sigma")
      ->expected(2);
  c->add_flag("--reference-images", o.reference_images, "Do not copy the images: the session names them where they are");
}

ImportCommand::~ImportCommand() = default;

bool ImportCommand::chosen() const { return command_ && command_->parsed(); }

int ImportCommand::run(std::ostream& out, std::ostream& err) {
  Options& o = *options_;
  cli::ImportArgs& a = o.args;
  using importer::RotationForm;
  a.format = *cli::parse_sample_format(o.format);
  a.source = o.source;
  a.directory = o.directory;
  if (!o.camera.empty()) a.camera_file = o.camera;
  if (!o.images.empty()) a.images_dir = o.images;
  if (!o.setup.empty()) a.setup = core::setup_from_string(o.setup);
  if (o.focal_length_px > 0) a.focal_length_px = o.focal_length_px;
  if (o.principal_point.size() == 2) a.principal_point_px = Eigen::Vector2d(o.principal_point[0], o.principal_point[1]);
  if (o.image_size.size() == 2) a.image_size_px = std::make_pair(o.image_size[0], o.image_size[1]);
  if (!o.quaternion_order.empty()) a.forced.rotation = o.quaternion_order == "xyzw" ? RotationForm::kQuaternionXyzw : RotationForm::kQuaternionWxyz;
  if (!o.matrix_layout.empty()) a.forced.rotation = o.matrix_layout == "rows" ? RotationForm::kMatrix : RotationForm::kMatrixTransposed;
  if (o.euler == "rotvec") {
    a.forced.rotation = RotationForm::kRotationVector;
  } else if (!o.euler.empty()) {
    try {
      a.forced.euler = core::EulerConvention::parse(o.euler);
      a.forced.rotation = RotationForm::kEuler;
    } catch (const std::invalid_argument& e) {
      err << "handeyectl import: --euler: " << e.what() << "\n";
      return cli::kExitUsage;
    }
  }
  if (!o.angle_units.empty()) a.forced.angle = o.angle_units == "deg" ? importer::AngleUnit::kDegrees : importer::AngleUnit::kRadians;
  if (!o.units.empty()) a.forced.length = o.units == "mm" ? importer::LengthUnit::kMillimetres : importer::LengthUnit::kMetres;
  if (o.inverse) a.forced.direction = importer::PoseDirection::kFlangeTBase;
  if (o.not_inverse) a.forced.direction = importer::PoseDirection::kBaseTFlange;
  a.detection.max_mask_rms_m = o.max_residual_mm * 1e-3;
  if (o.flange_sigma.size() == 2) {
    if (!(o.flange_sigma[0] >= 0 && o.flange_sigma[1] >= 0)) {
      err << "handeyectl import: --flange-pose-sigma: both values must be >= 0\n";
      return cli::kExitUsage;
    }
    a.flange_pose_sigma = std::make_pair(o.flange_sigma[0] * 1e-3, o.flange_sigma[1]);
  }
  a.copy_images = !o.reference_images;
  a.detector = cli::default_image_detector();
  return cli::run_import(a, out, err);
}

}  // namespace handeye::ctl
