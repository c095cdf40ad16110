"""Where the paddle and the ball are in a Breakout frame, and how far a predicted frame puts them.

Positions are in native pixels of the 210 × 160 screen (column, row of an object's centre),
whatever the frame size: a frame area-averaged to H × W is read on its own grid and mapped back.
The geometry was read off emulator frames against the RAM (``breakout.data.ram_objects``): the paddle
occupies rows 189–192 and 16 columns, the ball 4 rows × 2 columns, the play area between the
walls is columns 8–151, and the bricks end at row 92. The ball is searched for between the bricks
and the paddle (rows 94–187); in the brick rows or on the paddle it is reported as not found.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

NATIVE = (210, 160)
PADDLE_ROWS = (189, 193)  # [first, last + 1)
BALL_ROWS = (94, 188)
PLAY_COLUMNS = (8, 152)
BALL_PIXEL, BALL_SHAPE = 110 / 255, (4, 2)  # grey level; rows × columns
FOUND = 0.5  # the ball is shown where a blob holds at least half the ball's light
# A predicted ball counts as found only this close to the true ball's centre (native pixels): one ball
# height. Stated before any model was scored against it. The ball moves 5 pixels or more in 99% of
# steps in flight (median 9; over 3 steps median 25, 5% quantile 14: measured on 3 episodes of the
# controller), so copying the last frame does not find a moving ball.
FOUND_WITHIN = 4.0


def ram_positions(objects: np.ndarray) -> pd.DataFrame:
    """The RAM's truth as centres in native pixels, from ``EpisodeData.objects`` rows
    (paddle centre column, ball centre column, ball top row, ball in play)."""
    o = np.asarray(objects, dtype=float)
    return pd.DataFrame(
        {"paddle_x": o[:, 0] - 0.5, "ball_x": o[:, 1] - 0.5, "ball_y": o[:, 2] + 1.5, "ball_in_play": o[:, 3] > 0}
    )


def _inside(lo: int, hi: int, native: int, size: int) -> slice:
    """The pixels of a size-long axis lying wholly inside native pixels [lo, hi)."""
    scale = size / native
    return slice(int(np.ceil(lo * scale)), int(np.floor(hi * scale)))


def _touching(lo: int, hi: int, native: int, size: int) -> slice:
    """The pixels of a size-long axis that overlap native pixels [lo, hi)."""
    scale = size / native
    return slice(int(np.floor(lo * scale)), int(np.ceil(hi * scale)))


def _to_native(index: np.ndarray, native: int, size: int) -> np.ndarray:
    return (index + 0.5) * native / size - 0.5


def locate(frames: np.ndarray) -> pd.DataFrame:
    """Paddle and ball centres in frames (N, C, H, W), pixels in [0, 1] (uint8 is scaled).

    Paddle: the intensity-weighted mean column of the paddle rows (NaN if they are dark). Ball: the
    brightest pixel between the bricks and the paddle, and the weighted centre of a window the
    ball's size around it; ``ball_found`` when that window holds at least ``FOUND`` of the light a
    ball casts at this frame size (an area-averaged ball spreads its light, it does not lose it).
    """
    x = np.asarray(frames)
    x = x.astype(np.float64) / 255.0 if x.dtype == np.uint8 else x.astype(np.float64)
    x = x.mean(1)  # (N, H, W) grey level
    n, H, W = x.shape
    sr, sc = H / NATIVE[0], W / NATIVE[1]
    cols = _inside(*PLAY_COLUMNS, NATIVE[1], W)
    col_index = np.arange(W)[cols]
    paddle = x[:, _touching(*PADDLE_ROWS, NATIVE[0], H), cols].sum(1)  # (N, columns)
    mass = paddle.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        paddle_x = np.where(mass > 0, (paddle * col_index).sum(1) / mass, np.nan)
    rows = _inside(*BALL_ROWS, NATIVE[0], H)
    play = np.zeros_like(x)
    play[:, rows, cols] = x[:, rows, cols]
    peak_r, peak_c = np.divmod(play.reshape(n, -1).argmax(1), W)
    hr, hc = int(np.ceil(BALL_SHAPE[0] * sr)), int(np.ceil(BALL_SHAPE[1] * sc))
    light = BALL_PIXEL * BALL_SHAPE[0] * BALL_SHAPE[1] * sr * sc  # a whole ball's sum of grey levels here
    ball_y, ball_x, found = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool)
    for i in range(n):
        r0, c0 = max(peak_r[i] - hr, 0), max(peak_c[i] - hc, 0)
        win = play[i, r0 : peak_r[i] + hr + 1, c0 : peak_c[i] + hc + 1]
        total = win.sum()
        if total >= FOUND * light:
            rr, cc = np.mgrid[r0 : r0 + win.shape[0], c0 : c0 + win.shape[1]]
            ball_y[i], ball_x[i], found[i] = (win * rr).sum() / total, (win * cc).sum() / total, True
    return pd.DataFrame(
        {
            "paddle_x": _to_native(paddle_x, NATIVE[1], W),
            "ball_x": _to_native(ball_x, NATIVE[1], W),
            "ball_y": _to_native(ball_y, NATIVE[0], H),
            "ball_found": found,
        }
    )


def position_errors(predicted: np.ndarray, true: np.ndarray) -> pd.DataFrame:
    """Per frame: how far the predicted frame puts the paddle and the ball from where the true frame
    has them (native pixels; the same locator on both, so a perfect prediction scores zero).

    ``paddle_error`` = |Δ column|; ``ball_error`` = Euclidean distance, NaN unless both frames show a
    ball; ``ball_in_true``: the true frame shows a ball in the searched rows; ``ball_shown``: so does the
    prediction, anywhere; ``ball_found``: the prediction's ball lies within ``FOUND_WITHIN`` pixels of
    the true one.
    """
    p, t = locate(predicted), locate(true)
    both = p["ball_found"] & t["ball_found"]
    dist = np.hypot(p["ball_x"] - t["ball_x"], p["ball_y"] - t["ball_y"]).where(both)
    return pd.DataFrame(
        {
            "paddle_error": (p["paddle_x"] - t["paddle_x"]).abs().astype(np.float64),
            "ball_in_true": t["ball_found"],
            "ball_shown": both,
            "ball_found": both & (dist <= FOUND_WITHIN),
            "ball_error": dist,
        }
    )
