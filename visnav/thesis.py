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
    "THESIS_TEXT_PATHS",
    "claim",
    "normalise_text",
    "quotes",
    "quotes_not_in",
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
        The thesis's own words at that place, verbatim (up to whitespace).
    note : str
        Our description where the number is derived from the quote's table (a sum, a
        mean, a count), else empty.
    """

    key: str
    value: Any
    unit: str
    where: str
    quote: str
    note: str = ""


@dataclass(frozen=True)
class Claim:
    """One claim of the thesis that an experiment tests.

    Attributes
    ----------
    key : str
        Short name, e.g. ``"invariance_improves_detection"``.
    statement : str
        Our paraphrase: the claim in one sentence, as the project tests it.
    where : str
        Section, table or figure where the thesis makes it.
    quote : str
        The thesis's words at that place, verbatim (up to whitespace).
    notebook : str
        The notebook whose key figures test it (the first, when several do).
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

_T1_CAPTION = ("Sum of absolute differences between k-means image segmentation, color invariant path "
               "detection, and color based path detection.")
_T2_CAPTION = ("Comparison of the number of feature matches between grayscale and log-chromaticity "
               "projection images")

NUMBERS: dict[str, Number] = _numbers(
    Number("frame_shape", (240, 320), "px", "3.1",
           "all images are sampled at this resolution"),
    Number("cpu_ghz", 3.6, "GHz", "3.2", "a desktop machine equipped with a 3.6 GHz i7 processor"),
    Number("color_stage_s", 0.0156, "s", "3.2",
           "one frame is processed for color-invariance in .0156 seconds on average"),
    Number("color_stage_ms", 15.6, "ms", "3.2",
           "one frame is processed for color-invariance in .0156 seconds on average",
           note="the same time in milliseconds"),
    Number("frames_per_second", 60, "frames/s", "3.2",
           "This is fast enough to produce over sixty frames per second"),
    Number("theta_deg", 43.58, "deg", "4.1.2",
           "The value of $\\theta$ was chosen to be 43.58°, shown experimentally by Li et al. to be an "
           "acceptable approximation"),
    Number("placement_exponent", 6 / 5, "", "4.4, eq 6",
           "The exponent 6/5 on r is the relationship between radial distances of pixels versus "
           "actual units in the global scene, and was chosen experimentally"),
    Number("start_pose", (0.0, 0.0, 0.0), "m, m, rad", "4.5.2",
           "the starting pose of the robot is always [0 0 0] (x,y,theta)"),
    Number("orientation_bins", 8, "bins", "4.2",
           "Main orientation is the rotation describing the keypoint, and falls into one of eight "
           "bins for searching"),
    Number("descriptor_length", 128, "values", "4.2", "The result is a 128 value vector describing a keypoint"),
    Number("table1_sad_invariant", _TABLE1_INVARIANT, "pixels", "Table 1", _T1_CAPTION,
           note="the column with color invariant path detection, rows 1-9"),
    Number("table1_sad_color", _TABLE1_COLOR, "pixels", "Table 1", _T1_CAPTION,
           note="the column without color invariant path detection, rows 1-9"),
    Number("table1_sad_invariant_mean", sum(_TABLE1_INVARIANT) / len(_TABLE1_INVARIANT), "pixels",
           "Table 1", _T1_CAPTION, note="mean of rows 1-9 of the column with color invariance"),
    Number("table1_sad_color_mean", sum(_TABLE1_COLOR) / len(_TABLE1_COLOR), "pixels",
           "Table 1", _T1_CAPTION, note="mean of rows 1-9 of the column without color invariance"),
    Number("table1_rows_invariant_below_color", 9, "rows", "Table 1", _T1_CAPTION,
           note="rows 1-9 where the invariant SAD is below the color SAD (all nine); row 10 reads "
                "'Outperformed k-means'"),
    Number("table2_matches", _TABLE2, "matches", "Table 2", _T2_CAPTION),
    Number("table2_gray_total", sum(a for a, _ in _TABLE2), "matches", "Table 2", _T2_CAPTION,
           note="sum of the grayscale column"),
    Number("table2_invariant_total", sum(b for _, b in _TABLE2), "matches", "Table 2", _T2_CAPTION,
           note="sum of the log-chromaticity column"),
    Number("table2_meets_or_exceeds", sum(b >= a for a, b in _TABLE2) / len(_TABLE2), "fraction of pairs",
           "5.2, Table 2", "in many cases log-chromaticity meets or exceeds the number of matches "
           "as traditional grayscale techniques", note="4 of the 7 pairs of Table 2"),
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


#: The claims the reports test, in the order the index lists them: our statement, the
#: thesis's place and its verbatim words, the notebook that measures it.
CLAIMS: tuple[Claim, ...] = (
    Claim("invariance_improves_detection",
          "On held-out frames with truth the invariant detector finds the path better (IoU) than the "
          "same procedure on RGB colour, and about as well as k-means.",
          "5.1, Fig 8",
          "Note that color invariance outperforms color classification and is comparable to k-means "
          "clustering, even outperforming it in some instances, such as 10.", "02"),
    Claim("invariant_faster_than_kmeans",
          "The invariant detector takes much less time per frame than k-means clustering.",
          "5.1", "color invariant path detection also performs much faster than k-means clustering", "02"),
    Claim("table1_pattern",
          "In every Table 1 row the invariant detector is closer (SAD) to hand-tuned k-means than the "
          "colour one (thesis: 9 of 9 rows).",
          "Table 1", "Sum of absolute differences between k-means image segmentation, color invariant "
          "path detection, and color based path detection.", "02"),
    Claim("and_reduces_noise",
          "AND-ing the L2 and log-chroma masks gives a better path mask (IoU with the truth) than either "
          "band alone: the noise it removes outweighs the path it loses.",
          "4.1.3", "Since both models are susceptible to different types of error, the AND operator "
          "significantly reduces the amount of noise in the image.", "01"),
    Claim("l2_removes_shadow",
          "The L2-normalised image leaves less of a cast shadow than grayscale.",
          "4.1.1", "derived from a method proposed by Xu et al. [18] to remove shadows from single images", "01"),
    Claim("theta_acceptable",
          "The fixed 43.58° removes about as much shadow as the direction calibrated on the data.",
          "4.1.2", "The value of $\\theta$ was chosen to be 43.58°, shown experimentally by Li et al. to be "
          "an acceptable approximation.", "01"),
    Claim("invariant_removes_shadow",
          "The log-chroma image leaves almost none of a cast shadow (far less than grayscale) while "
          "different surfaces stay apart.",
          "4.1.2, Fig 2", "Note that shadowing in the path is nearly invisible, while color differences "
          "(such as in the bottom right of the image) are preserved.", "01"),
    Claim("table2_pattern",
          "SIFT on the log-chroma image meets or exceeds grayscale's number of matches in many pairs "
          "(Table 2: 4 of 7) without losing match precision.",
          "5.2, Table 2", "Comparing the grayscale SIFT feature matching with the log-chromaticity "
          "projection SIFT feature matching shows that in many cases log-chromaticity meets or exceeds "
          "the number of matches as traditional grayscale techniques.", "03"),
    Claim("fewer_shadow_keypoints",
          "A smaller share of corners (Harris, Shi-Tomasi) falls on shadow edges in the log-chroma image "
          "than in grayscale, on photos and on rendered frames.",
          "5.2, Fig 9", "It is easy to see that there are many more keypoints detected in the grayscale "
          "(left) image which fall directly onto shadow edges and features.", "03"),
    Claim("grayscale_wrong_matches",
          "Grayscale SIFT matches are wrong more often than log-chroma ones under shadows (lower match "
          "precision).",
          "5.2, Fig 11", "Note the incorrect matches from the grayscale images due to shadowing.", "03"),
    Claim("sift_in_path_localises",
          "SIFT restricted to the detected path gives better odometry than SIFT on the full frame.",
          "4.2", "To avoid making these calculations, the SIFT keypoint detection and descriptors are only "
          "computed on the binary classified output from the method of path identification in 4.1.", "05"),
    Claim("window_speeds_matching",
          "Searching matches in an expected-location window takes less time than searching the whole "
          "frame.",
          "4.2", "This helps speed up computation time when matching features.", "03"),
    Claim("localisation_improves",
          "SIFT odometry on the log-chroma image inside the path mask drifts less (ATE) than the same on "
          "grayscale.",
          "Abstract", "The results show a vast improvement over traditional intensity-based algorithms "
          "both in navigation and localization.", "05"),
    Claim("view_maps_from_invariance",
          "Path masks from the colour-invariant detector, placed with the odometry, build a view map "
          "that matches the true map.",
          "5.3", "However, when combined with the color invariant path recognition presented in this "
          "thesis, it is easy to create view and cost maps for initial mapping purposes", "04"),
    Claim("filter_beats_odometry",
          "Driven by real visual odometry, the particle filter's pose is closer to the truth than the "
          "odometry alone.",
          "5.3", "it should be noted that without proper filters and estimators error propagation will "
          "show large drifts from the true traveled path, as with any motion estimation", "06"),
    Claim("pf_more_robust_than_ekf",
          "The particle filter's pose error is lower than an EKF's on the same runs.",
          "4.4", "This makes the particle filter SLAM solution more robust than traditional EKF methods, "
          "as particles with erroneous estimates will lie further from the center of the belief "
          "distribution, and thus less likely to be chosen when resampling.", "06"),
    Claim("or_keeps_permanent_obstacles",
          "OR-ing the frames' masks into the map keeps a permanent obstacle marked and fills one that "
          "moves.",
          "4.5.2", "Also, because of the OR operation applied, permanent obstacles are preserved while "
          "moving obstacles become filled.", "07"),
    Claim("density_map_unblocks",
          "On the pixel-density cost map, isolated misclassified pixels no longer block plans that the "
          "binary mask blocks.",
          "4.6", "Without any further processing or decision making, a single pixel declared not "
          "traversable can hinder the robot's efficiency in traveling, and perhaps even impede it "
          "completely.", "07"),
    Claim("field_local_minima",
          "The tilted potential field can stop in a local minimum short of the goal.",
          "4.6", "Of course, potential fields always run the possibility of running into local minima", "07"),
    Claim("planning_on_masks",
          "A planner run on the detected mask reaches a goal taken from the true path, and its plan stays "
          "on the true path.",
          "5.5", "Given the binary output from color invariance path detection, practically any navigation "
          "algorithm may be run.", "07"),
    Claim("real_time",
          "The whole step (colour stage, path detection, SIFT inside the path, particle filter and "
          "planning) fits a video frame rate, the colour stage alone sixty frames per second.",
          "3.2", "This is fast enough to produce over sixty frames per second, fast enough for additional "
          "implementations of SIFT (or other feature detection and description algorithms), particle "
          "filter software, and nearly any path planning and obstacle avoidance method desired.", "01"),
    Claim("navigation_improves",
          "Closing the loop, the thesis's invariant detector drives a robot to its goal more often than "
          "colour classification on the same worlds (paired).",
          "Abstract", "The results show a vast improvement over traditional intensity-based algorithms "
          "both in navigation and localization.", "08"),
    Claim("vision_sole_sensor",
          "With the camera as its only sensor (visual odometry, detected path) a robot reaches its goal "
          "in most worlds.",
          "6.1", "The results also show that using computer vision as a sole means of data acquisition is "
          "not only feasible, but offers advantages such as path recognition and color information over "
          "other sensory methods.", "08"),
)


#: Where the thesis text may be found to check the quotes (not part of the repository).
THESIS_TEXT_PATHS = ("../shared/thesis/thesis.md", "/work/shared/thesis/thesis.md")


def normalise_text(text: str) -> str:
    """``text`` with every run of whitespace one space, for comparing quotes with the thesis."""
    return " ".join(str(text).split())


def quotes() -> list[tuple[str, str, str]]:
    """Every quote this module keeps: ``(name, where, quote)`` for numbers and claims."""
    return ([(f"number {n.key}", n.where, n.quote) for n in NUMBERS.values()]
            + [(f"claim {c.key}", c.where, c.quote) for c in CLAIMS])


def quotes_not_in(thesis_text: str) -> list[str]:
    """The names of the quotes that are not verbatim in ``thesis_text`` (after
    :func:`normalise_text` on both); empty when every quote is found."""
    text = normalise_text(thesis_text)
    return [name for name, _, q in quotes() if normalise_text(q) not in text]


def claim(key: str) -> Claim:
    """The claim named ``key`` (see :data:`CLAIMS`)."""
    for c in CLAIMS:
        if c.key == key:
            return c
    raise KeyError(f"no thesis claim named {key!r}; known: {', '.join(c.key for c in CLAIMS)}")
