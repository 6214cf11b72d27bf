//! Reading and writing images, disparity maps (PFM, 16-bit PNG) and dataset layouts.
