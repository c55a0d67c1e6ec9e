"""MediaPipe 1.2.3's PoseLandmarker needs a ``.task`` bundle; the registry only has the raw
BlazePose models (in the mediapipe 0.10.21 wheels, `ams fetch`). Built once into the cache:
each model gets the TFLite image-normalisation metadata the Tasks API reads (detector
mean 127.5 / std 127.5, landmark model mean 0 / std 255, as the legacy graph fed them),
written with MediaPipe's own metadata writer, and the two go into one bundle under the
names PoseLandmarker looks for."""

from __future__ import annotations

import os
import sys
import types
from pathlib import Path

from ams.assets import POSE_MODELS, require

BUNDLE = "pose_landmarker_full.task"
DETECTOR = ("detection/pose_detection.tflite", 127.5, 127.5, 2)  # file, mean, std, outputs
LANDMARKER = ("landmark/pose_landmark_full.tflite", 0.0, 255.0, 5)


def _metadata_writer():
    """MediaPipe's metadata writer. Its wheel lacks one compiled helper, which only reports
    the minimum metadata-parser version; image normalisation and plain outputs are in the
    first parser version, 1.0.0, so a stand-in returns that."""
    name = "mediapipe.tasks.cc.metadata.python._pywrap_metadata_version"
    if name not in sys.modules:
        import mediapipe.tasks  # noqa: F401  (the real parent packages first)

        parts = name.split(".")
        for i in range(3, len(parts)):
            package = ".".join(parts[:i])
            if package not in sys.modules:
                module = types.ModuleType(package)
                module.__path__ = []  # type: ignore[attr-defined]
                sys.modules[package] = module
        helper = types.ModuleType(name)
        helper.GetMinimumMetadataParserVersion = lambda buffer: "1.0.0"  # type: ignore
        sys.modules[name] = helper
        sys.modules[".".join(parts[:-1])]._pywrap_metadata_version = helper  # type: ignore
    from mediapipe.tasks.python.metadata.metadata_writers import (
        metadata_writer,
        model_asset_bundle_utils,
    )

    return metadata_writer, model_asset_bundle_utils


def _with_metadata(writer, path: Path, mean: float, std: float, outputs: int) -> bytes:
    w = writer.MetadataWriter.create(bytearray(path.read_bytes()))
    w.add_general_info(path.stem, "BlazePose (MediaPipe)")
    w.add_image_input(norm_mean=[mean], norm_std=[std])
    for i in range(outputs):
        w.add_feature_output(name=f"output_{i}")
    model, _ = w.populate()
    return bytes(model)


def pose_task_path() -> Path:
    """The bundle in the cache, built on first use from the fetched models."""
    root = require(POSE_MODELS)
    bundle = root / BUNDLE
    if bundle.exists():
        return bundle
    writer, bundler = _metadata_writer()
    models = {name: _with_metadata(writer, root / file, mean, std, outputs)
              for name, (file, mean, std, outputs) in (("pose_detector.tflite", DETECTOR),
                                                       ("pose_landmarks_detector.tflite",
                                                        LANDMARKER))}
    partial = bundle.with_name(f".{bundle.name}.partial")
    bundler.create_model_asset_bundle(models, str(partial))
    os.replace(partial, bundle)  # complete or absent, never half written
    return bundle
