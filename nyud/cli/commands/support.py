"""``nyud support import|export|validate|show``: support relations of an annotation folder."""

from __future__ import annotations

from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "support", help="support relations: NYU support_labels.mat import/export, validate, draw",
        description="Support relations between the regions of annotated frames (thesis chapter 7). "
                    "The NYU form (support_labels.mat) numbers regions on the 427x561 cropped "
                    "image with regions under 10 pixels dropped; nyud keeps relations keyed by "
                    "(label, instance). See docs/annotations.md.")
    sub = parser.add_subparsers(dest="support_command", metavar="ACTION")
    sub.required = True

    exp = sub.add_parser("export", help="write support_labels.mat from an annotation folder",
                         description="Write supportLabels (one N x 3 [supported supporter type] "
                                     "array per frame, in frame-id order or --frames order).")
    exp.add_argument("annotations", type=Path, help="annotation folder")
    exp.add_argument("-o", "--output", type=Path, required=True, help="support_labels.mat to write")
    _common(exp)
    exp.set_defaults(func=run_export)

    imp = sub.add_parser("import", help="read support_labels.mat into an annotation folder",
                         description="Convert supportLabels rows (region ids of each frame's "
                                     "cropped instance map) into (label, instance) relations and "
                                     "write a copy of the annotation folder with them.")
    imp.add_argument("support_mat", type=Path, help="support_labels.mat")
    imp.add_argument("--annotations", type=Path, required=True,
                     help="annotation folder whose label/instance maps the region ids refer to")
    imp.add_argument("-o", "--output", type=Path, required=True,
                     help="annotation folder to write (the input is never modified)")
    _common(imp)
    imp.set_defaults(func=run_import)

    val = sub.add_parser("validate", help="check every frame's relations",
                         description="Report every problem (missing region, self support, bad "
                                     "type, supported floor, cycle, duplicate) with frame and "
                                     "region; exit 2 if there is any.")
    val.add_argument("annotations", type=Path, help="annotation folder")
    val.add_argument("--frame", action="append", default=None, help="only this frame id (repeatable)")
    val.set_defaults(func=run_validate)

    show = sub.add_parser("show", help="draw one frame's relations over its image to a PNG",
                          description="Arrows go from each supported region to its supporter: "
                                      "solid green = from below, dashed orange = from behind.")
    show.add_argument("frame_annotation", type=Path,
                      help="a frame's .npz in an annotation folder (ANNOTATIONS/<scene>/<stem>.npz)")
    show.add_argument("--image", type=Path, default=None, help="the frame's RGB image (default: grey)")
    show.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    show.set_defaults(func=run_show)


def _common(parser) -> None:
    parser.add_argument("--frames", type=Path, default=None,
                        help="text file of frame ids, one per line, giving the image order "
                             "(default: sorted frame ids)")
    parser.add_argument("--no-crop", action="store_true",
                        help="number regions on the full image instead of NYU's 427x561 crop")


def _frame_order(args, available: list[str]) -> list[str]:
    from nyud.errors import InputFormatError

    if args.frames is None:
        return available
    try:
        wanted = [line.strip() for line in args.frames.read_text(encoding="utf-8").splitlines()]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFormatError(f"cannot read frame list ({exc})", path=args.frames) from None
    wanted = [w for w in wanted if w and not w.startswith("#")]
    missing = sorted(set(wanted) - set(available))
    if missing:
        raise InputFormatError("frame ids without an annotation", path=args.frames,
                               field="frame_id", expected="ids of the annotation folder",
                               got=missing[:5])
    return wanted


def run_export(args) -> int:
    from nyud.annotations.io import frame_ids, read_annotation, read_vocabulary
    from nyud.annotations.support import to_nyu_rows, write_support_mat

    names = read_vocabulary(args.annotations)
    order = _frame_order(args, frame_ids(args.annotations))
    rows, dropped = [], 0
    for frame_id in order:
        frame_rows, lost = to_nyu_rows(read_annotation(args.annotations, frame_id, names),
                                       crop=not args.no_crop)
        rows.append(frame_rows)
        dropped += len(lost)
    write_support_mat(args.output, rows)
    print(f"wrote {args.output}: {len(rows)} frame(s), {sum(len(r) for r in rows)} row(s); "
          f"{dropped} relation(s) not representable (region cropped away or < 10 px)")
    return 0


def run_import(args) -> int:
    import shutil

    from nyud.annotations.io import (
        frame_ids,
        read_annotation,
        read_vocabulary,
        write_annotations,
    )
    from nyud.annotations.support import from_nyu_rows, read_support_mat
    from nyud.errors import InputFormatError, UserError
    from nyud.records import Annotation

    if args.output.resolve() == args.annotations.resolve():
        raise UserError("the output must differ from the input annotation folder", path=args.output)
    names = read_vocabulary(args.annotations)
    order = _frame_order(args, frame_ids(args.annotations))
    per_image = read_support_mat(args.support_mat)
    if len(per_image) != len(order):
        raise InputFormatError("supportLabels has another number of images than the frame order",
                               path=args.support_mat, field="supportLabels",
                               expected=len(order), got=len(per_image))
    out = {}
    for frame_id, rows in zip(order, per_image):
        a = read_annotation(args.annotations, frame_id, names)
        relations = from_nyu_rows(rows, a.labels, a.instances, crop=not args.no_crop,
                                  frame=frame_id, names=names)
        out[frame_id] = Annotation(a.labels, a.instances, a.names, relations, frame_id=frame_id)
    write_annotations(args.output, out, names)
    report = args.annotations / "import-report.json"
    if report.is_file() and not (args.output / report.name).exists():
        shutil.copyfile(report, args.output / report.name)
    print(f"wrote {args.output}: {len(out)} frame(s), "
          f"{sum(len(a.support) for a in out.values())} relation(s)")
    return 0


def run_validate(args) -> int:
    from nyud.annotations.io import frame_ids, read_annotation, read_vocabulary
    from nyud.annotations.support import validate_support
    from nyud.errors import ValidationError

    names = read_vocabulary(args.annotations)
    ids = args.frame or frame_ids(args.annotations)
    problems = relations = 0
    for frame_id in ids:
        annotation = read_annotation(args.annotations, frame_id, names)
        relations += len(annotation.support)
        for issue in validate_support(annotation):
            problems += 1
            print(f"frame {frame_id}: {issue}")
    if problems:
        raise ValidationError(f"{problems} support problem(s) in {len(ids)} frame(s) (listed above)",
                              path=args.annotations)
    print(f"{len(ids)} frame(s), {relations} relation(s): no problems")
    return 0


def run_show(args) -> int:
    import cv2

    from nyud.annotations.drawing import save_support_png
    from nyud.annotations.io import read_annotation
    from nyud.errors import InputFormatError, ValidationError

    path = args.frame_annotation
    if path.suffix != ".npz" or not path.is_file():
        raise InputFormatError("expected a frame's .npz in an annotation folder", path=path,
                               expected="ANNOTATIONS/<scene>/<stem>.npz", got=str(path))
    folder, frame_id = path.parent.parent, f"{path.parent.name}/{path.stem}"
    annotation = read_annotation(folder, frame_id)
    image = None
    if args.image is not None:
        bgr = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputFormatError("not a readable image", path=args.image)
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        if image.shape[:2] != annotation.shape:
            raise ValidationError("image and annotation differ in size", path=args.image,
                                  expected=f"{annotation.shape[1]}x{annotation.shape[0]}",
                                  got=f"{image.shape[1]}x{image.shape[0]}")
    save_support_png(args.output, annotation, image, title=frame_id)
    print(f"wrote {args.output}: {len(annotation.support)} relation(s) of {frame_id}")
    return 0
