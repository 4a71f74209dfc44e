"""The ranges of Test Set 2's pixel corruptions, in 0-255 units: one source for the dataset's
augmentations (perception.augment, OpenCV) and the training-time enhancement (learned, torch
and numpy only), so the two cannot drift apart."""

GAUSSIAN_SIGMA = (8.0, 25.0)
UNIFORM_HALF_WIDTH = (15.0, 40.0)
SALT_AND_PEPPER_FRACTION = (0.01, 0.05)
RGB_GAIN = (0.75, 1.25)
RGB_OFFSET = (-25.0, 25.0)
