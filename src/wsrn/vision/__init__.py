"""Vision layer: local features (SIFT, MoBIF), descriptor clouds, recognition, stereo distance, the visual fix."""

from wsrn.vision._blur import BlurWindows, EgoMotion, analyse_blur, predicted_blur
from wsrn.vision._cloud import CloudError, DescriptorCloud, build_cloud, cloud_info
from wsrn.vision._features import (
    METHODS,
    MOBIF_RATIO,
    Features,
    VisionError,
    apply_motion_blur,
    estimate_motion_blur,
    extract,
    load_features,
    match_descriptors,
    motion_blur_kernel,
    save_features,
)
from wsrn.vision._fix import VisualFix, object_fix
from wsrn.vision._prior import PredictedRegion, predicted_region
from wsrn.vision._recognition import Detection, Recognition, Recognizer, log_nfa, recognize_images
from wsrn.vision._sequence import (
    EvidenceModel,
    SequenceDecision,
    SequenceRecognizer,
    accumulate_evidence,
    calibrate_threshold,
    frame_sharpness,
    recognize_sequence,
)
from wsrn.vision._stereo import (
    Rectifier,
    StereoCalibration,
    StereoError,
    StereoResult,
    depth_from_disparity,
    load_calibration,
    stereo_object_distance,
)

__all__ = [
    "METHODS",
    "MOBIF_RATIO",
    "BlurWindows",
    "CloudError",
    "Detection",
    "DescriptorCloud",
    "EvidenceModel",
    "Features",
    "PredictedRegion",
    "Recognition",
    "Recognizer",
    "Rectifier",
    "SequenceDecision",
    "SequenceRecognizer",
    "StereoCalibration",
    "StereoError",
    "StereoResult",
    "VisionError",
    "VisualFix",
    "EgoMotion",
    "analyse_blur",
    "accumulate_evidence",
    "apply_motion_blur",
    "build_cloud",
    "calibrate_threshold",
    "cloud_info",
    "depth_from_disparity",
    "estimate_motion_blur",
    "extract",
    "frame_sharpness",
    "load_calibration",
    "load_features",
    "log_nfa",
    "match_descriptors",
    "motion_blur_kernel",
    "object_fix",
    "predicted_blur",
    "predicted_region",
    "recognize_images",
    "recognize_sequence",
    "save_features",
    "stereo_object_distance",
]
