"""The values a bin's outline and floor pattern take (the conjunction track's attributes), in
the order their indices follow wherever a bin's attributes are labels (BinLabels)."""

SHAPES = ("rectangular", "square", "round", "hexagonal", "triangular")
PATTERNS = ("plain", "stripes", "checks", "dots", "cross")
