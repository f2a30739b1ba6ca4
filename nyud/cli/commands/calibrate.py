"""``nyud calibrate CALIB_DIR -o CAM.json``: Kinect RGB/IR calibration from checkerboards."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _pattern(text: str) -> tuple[int, int]:
    cols, sep, rows = text.lower().partition("x")
    try:
        return int(cols), int(rows)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected COLUMNSxROWS of inner corners such as 9x6, got {text!r}") from None


def _offset(text: str) -> tuple[float, float]:
    try:
        dx, dy = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected DX,DY pixels such as -4.8,-3.9, got {text!r}") from None
    return dx, dy


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "calibrate", help="calibrate the RGB and IR cameras from checkerboard images",
        description="Detect a checkerboard in CALIB_DIR/rgb/* and CALIB_DIR/ir/* (pairs share a "
                    "file name), calibrate both cameras (intrinsics, k1 k2 p1 p2 k3) and their "
                    "extrinsics with OpenCV, and write the camera parameters as JSON. If "
                    "CALIB_DIR/truth.json exists (synthetic data), the errors against it are "
                    "printed. See docs/capture.md.")
    parser.add_argument("calib_dir", type=Path, help="folder with rgb/ and ir/ image folders")
    parser.add_argument("-o", "--output", type=Path, required=True, help="camera JSON to write")
    parser.add_argument("--pattern", type=_pattern, default=None,
                        help="inner corners COLUMNSxROWS (default: from CALIB_DIR/board.json)")
    parser.add_argument("--square", type=float, default=None,
                        help="square size in metres (default: from CALIB_DIR/board.json)")
    parser.add_argument("--ir-depth-offset", type=_offset, default=(0.0, 0.0), metavar="DX,DY",
                        help="pixel shift of the depth image against the IR image (a real "
                             "Kinect's is a few pixels; write --ir-depth-offset=-4.8,-3.9 for negative "
                             "values); default 0,0")
    parser.add_argument("--truth", type=Path, default=None,
                        help="true camera JSON to compare with (default CALIB_DIR/truth.json)")
    parser.add_argument("--report", type=Path, default=None,
                        help="also write the fit and error report as JSON here")
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.camera import CameraParams
    from nyud.capture.calibration import calibrate_folder, compare_to_truth
    from nyud.io import atomic_write_text

    result = calibrate_folder(args.calib_dir, pattern=args.pattern, square_size=args.square,
                              ir_to_depth_offset=args.ir_depth_offset)
    result.camera.save(args.output)
    report = result.report()
    print(f"rgb: {result.rgb.views} views, RMS {result.rgb.rms:.3f} px; "
          f"ir: {result.ir.views} views, RMS {result.ir.rms:.3f} px; "
          f"stereo: {result.pairs} pairs, RMS {result.stereo_rms:.3f} px; "
          f"{len(result.rejected)} images without a detected board")
    for name, fit in (("rgb", result.rgb), ("ir", result.ir)):
        i, sd = fit.intrinsics, fit.std
        print(f"{name}: fx {i.fx:.2f} ± {sd['fx']:.2f}, fy {i.fy:.2f} ± {sd['fy']:.2f}, "
              f"cx {i.cx:.2f} ± {sd['cx']:.2f}, cy {i.cy:.2f} ± {sd['cy']:.2f} px "
              f"(1 sigma from the fit)")
    truth_path = args.truth or args.calib_dir / "truth.json"
    if truth_path.is_file():
        truth = CameraParams.load(truth_path)
        errors = compare_to_truth(result.camera, truth, result.corners)
        report["errors_vs_truth"] = errors
        cover = result.coverage()
        for cam in ("rgb", "depth"):
            e = errors[cam]
            print(f"{cam} vs truth: fx {e['fx']:.3f} fy {e['fy']:.3f} cx {e['cx']:.3f} "
                  f"cy {e['cy']:.3f} px; model displacement RMS "
                  f"{e['rms_pixel_displacement']:.3f} px (max {e['max_pixel_displacement']:.3f}) "
                  f"over the image, RMS {e['covered_rms_pixel_displacement']:.3f} px "
                  f"(max {e['covered_max_pixel_displacement']:.3f}) over the "
                  f"{100 * cover[cam]:.0f}% the boards covered")
        ex = errors["extrinsics"]
        print(f"extrinsics vs truth: rotation {ex['rotation_deg']:.4f} deg, "
              f"translation {ex['translation_mm']:.3f} mm")
    if args.report:
        atomic_write_text(args.report, json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.output}")
    return 0
