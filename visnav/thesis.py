"""Every number and claim this project quotes from the thesis, in one place.

West (2014), *Enhanced Visual Navigation for Mobile Robots* (the thesis). Each entry carries
where it is stated (section, table, figure or equation) and a short quote, so a report can
put the thesis's own words beside the measured value. Experiments and reports take their
thesis numbers from here; nothing else in the project types them.

This module imports nothing from the rest of the package, so every stage may use it.

Examples
--------
>>> from visnav import thesis
>>> thesis.value("theta_deg")
43.58
>>> thesis.NUMBERS["color_stage_ms"].where
'3.2'
>>> sum(a for a, _ in thesis.value("table2_matches"))
202
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = [
    "Claim",
    "Number",
    "CLAIMS",
    "NUMBERS",
    "cite",
    "claim",
    "value",
]


@dataclass(frozen=True)
class Number:
    """One number quoted from the thesis.

    Attributes
    ----------
    key : str
        The name used across the project, e.g. ``"theta_deg"``.
    value : Any
        The number (or a tuple of numbers for a table column).
    unit : str
        Its unit ("" for counts and ratios).
    where : str
        Section, table, figure or equation of the thesis, e.g. ``"4.1.2"`` or ``"Table 1"``.
    quote : str
        A short quote from that place.
    """

    key: str
    value: Any
    unit: str
    where: str
    quote: str


@dataclass(frozen=True)
class Claim:
    """One claim of the thesis that an experiment tests.

    Attributes
    ----------
    key : str
        Short name, e.g. ``"invariance_improves_detection"``.
    statement : str
        The claim in one sentence, as the project tests it.
    where : str
        Section, table or figure where the thesis makes it.
    quote : str
        A short quote from that place.
    notebook : str
        The notebook whose key figures test it.
    """

    key: str
    statement: str
    where: str
    quote: str
    notebook: str


def _numbers(*items: Number) -> dict[str, Number]:
    return {n.key: n for n in items}


#: Table 1 (5.1): E_SAD against hand-tuned k-means per image, rows 1-9; row 10 has no number.
_TABLE1_INVARIANT = (1764, 6716, 8775, 415, 5403, 1208, 4518, 4925, 11775)
_TABLE1_COLOR = (19341, 15637, 19218, 8129, 10165, 11746, 18027, 17318, 24049)
#: Table 2 (5.2): (grayscale matches, log-chromaticity matches) for seven private pairs.
_TABLE2 = ((10, 25), (4, 4), (25, 22), (125, 103), (34, 18), (1, 1), (3, 4))

NUMBERS: dict[str, Number] = _numbers(
    Number("frame_shape", (240, 320), "px", "3.1",
           "all images are sampled at this resolution [240x320]"),
    Number("cpu_ghz", 3.6, "GHz", "3.2", "a desktop machine equipped with a 3.6 GHz i7 processor"),
    Number("color_stage_s", 0.0156, "s", "3.2",
           "one frame is processed for color-invariance in .0156 seconds on average"),
    Number("color_stage_ms", 15.6, "ms", "3.2",
           "one frame is processed for color-invariance in .0156 seconds on average"),
    Number("frames_per_second", 60, "frames/s", "3.2",
           "fast enough to produce over sixty frames per second"),
    Number("theta_deg", 43.58, "deg", "4.1.2",
           "The value of θ was chosen to be 43.58°, shown experimentally by Li et al. to be an "
           "acceptable approximation"),
    Number("placement_exponent", 6 / 5, "", "4.4, eq 6",
           "The exponent 6/5 on r is the relationship between radial distances of pixels versus "
           "actual units in the global scene, and was chosen experimentally"),
    Number("start_pose", (0.0, 0.0, 0.0), "m, m, rad", "4.5.2",
           "the starting pose of the robot is always [0 0 0] (x,y,theta)"),
    Number("orientation_bins", 8, "bins", "4.2",
           "Main orientation ... falls into one of eight bins for searching"),
    Number("descriptor_length", 128, "values", "4.2", "The result is a 128 value vector"),
    Number("table1_sad_invariant", _TABLE1_INVARIANT, "pixels", "Table 1",
           "E_SAD with Color Invariant path detection"),
    Number("table1_sad_color", _TABLE1_COLOR, "pixels", "Table 1",
           "E_SAD without Color Invariant path detection"),
    Number("table1_sad_invariant_mean", sum(_TABLE1_INVARIANT) / len(_TABLE1_INVARIANT), "pixels",
           "Table 1", "mean of rows 1-9, E_SAD with Color Invariant path detection"),
    Number("table1_sad_color_mean", sum(_TABLE1_COLOR) / len(_TABLE1_COLOR), "pixels",
           "Table 1", "mean of rows 1-9, E_SAD without Color Invariant path detection"),
    Number("table1_rows_invariant_below_color", 9, "rows", "Table 1",
           "rows 1-9: invariant SAD below color SAD in every row; row 10 'Outperformed k-means'"),
    Number("table2_matches", _TABLE2, "matches", "Table 2",
           "Comparison of the number of feature matches between grayscale and log-chromaticity "
           "projection images"),
    Number("table2_gray_total", sum(a for a, _ in _TABLE2), "matches", "Table 2",
           "sum of the 'Number of grayscale matches' column"),
    Number("table2_invariant_total", sum(b for _, b in _TABLE2), "matches", "Table 2",
           "sum of the 'Number of log-chromaticity matches' column"),
    Number("table2_meets_or_exceeds", sum(b >= a for a, b in _TABLE2) / len(_TABLE2), "fraction of pairs",
           "5.2, Table 2", "in many cases log-chromaticity meets or exceeds the number of matches "
           "as traditional grayscale techniques (4 of 7 pairs)"),
)


def value(key: str) -> Any:
    """The thesis's number named ``key`` (see :data:`NUMBERS`).

    Raises
    ------
    KeyError
        If the thesis quotes no number under that name; the message lists the names.
    """
    try:
        return NUMBERS[key].value
    except KeyError:
        raise KeyError(f"no thesis number named {key!r}; known: {', '.join(NUMBERS)}") from None


def cite(key: str) -> str:
    """The thesis's number ``key`` with its unit, where it is stated and the quote, for a
    report's prose, e.g. ``'15.6 ms (thesis 3.2: "one frame is processed ...")'``.

    Examples
    --------
    >>> cite("cpu_ghz")
    '3.6 GHz (thesis 3.2: "a desktop machine equipped with a 3.6 GHz i7 processor")'
    """
    n = NUMBERS[key] if key in NUMBERS else value(key)  # value() raises the KeyError with the names
    v = n.value
    text = "×".join(f"{x:g}" for x in v) if isinstance(v, tuple) else f"{v:g}"
    return f'{text}{" " + n.unit if n.unit else ""} (thesis {n.where}: "{n.quote}")'


#: The claims the reports test, in the order the index lists them.
CLAIMS: tuple[Claim, ...] = (
    Claim("invariance_improves_detection",
          "Colour-invariant path detection finds the path better than the same procedure on RGB.",
          "5.1, Fig 8", "Note that color invariance outperforms color classification", "02"),
    Claim("table1_pattern",
          "In Table 1 the invariant detector is closer to hand-tuned k-means than the colour one "
          "in every row.",
          "Table 1", "E_SAD with color invariance below E_SAD without, rows 1-9", "02"),
    Claim("and_reduces_noise",
          "AND-ing the L2 and log-chroma masks removes noise each model alone lets through.",
          "4.1.3", "Since both models are susceptible to different types of error, the AND "
          "operator significantly reduces the amount of noise", "01"),
    Claim("theta_acceptable",
          "43.58° is an acceptable projection direction: it removes about as much shadow as the "
          "direction calibrated on the data.",
          "4.1.2", "43.58°, shown experimentally by Li et al. to be an acceptable approximation", "01"),
    Claim("invariant_removes_shadow",
          "The log-chroma image leaves far less of a cast shadow than grayscale.",
          "4.1.2, Fig 2", "Note that shadowing in the path is nearly invisible", "01"),
    Claim("table2_pattern",
          "SIFT on the log-chroma image meets or exceeds grayscale's match count in many pairs "
          "(thesis: 4 of 7).",
          "5.2, Table 2", "in many cases log-chromaticity meets or exceeds the number of matches", "03"),
    Claim("fewer_shadow_keypoints",
          "Fewer corners fall on shadow edges in the log-chroma image than in grayscale.",
          "5.2, Fig 9", "there are many more keypoints detected in the grayscale (left) image which "
          "fall directly onto shadow edges", "03"),
    Claim("localisation_improves",
          "Colour invariance improves localisation: odometry on the invariant image drifts less "
          "than on grayscale.",
          "Abstract, 6.1", "The results show a vast improvement over traditional intensity-based "
          "algorithms both in navigation and localization", "04"),
    Claim("filter_beats_odometry",
          "The particle filter's pose estimate is closer to the truth than visual odometry alone.",
          "4.4, 5.4", "particles with erroneous estimates will lie further from the center of the "
          "belief distribution", "06"),
    Claim("real_time",
          "The colour stage runs at over 60 frames per second, leaving time for features, the "
          "filter and planning.",
          "3.2", "fast enough to produce over sixty frames per second", "01"),
    Claim("planning_on_masks",
          "A planner run on the detected mask (binary or pixel density) reaches the chosen goal.",
          "5.5, Fig 20", "practically any navigation algorithm may be run", "07"),
    Claim("navigation_improves",
          "Colour invariance improves navigation: the thesis's detector drives a robot to its goal "
          "more often than colour classification.",
          "Abstract, 6.1", "a vast improvement over traditional intensity-based algorithms both in "
          "navigation and localization", "08"),
)


def claim(key: str) -> Claim:
    """The claim named ``key`` (see :data:`CLAIMS`)."""
    for c in CLAIMS:
        if c.key == key:
            return c
    raise KeyError(f"no thesis claim named {key!r}; known: {', '.join(c.key for c in CLAIMS)}")
