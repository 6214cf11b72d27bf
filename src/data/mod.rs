//! Training data: procedural stereo scenes and augmentation (spec §18.3, §18.6).
