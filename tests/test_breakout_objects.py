"""The object locator against the emulator's RAM, and the object-position error of predicted frames."""

import numpy as np
import pytest

from paperlib.breakout import data as B
from paperlib.breakout import objects as O


@pytest.fixture(scope="module")
def episode():
    """400 steps of real play (the ε-greedy controller), native grey frames and RAM objects."""
    env = B.make_env(4, 0.0, True)
    env.reset(seed=5)
    ep = B.play(env, B.EpsilonGreedy(B.BallTracker(4), 0.05, np.random.default_rng(5)), 400)
    env.close()
    return np.stack(ep["frames"]), O.ram_positions(np.array(ep["objects"]))


@pytest.mark.parametrize(
    "shape,paddle_tol,ball_tol,found",
    [
        ((1, 210, 160), 0.5, 0.75, 0.99),  # native: exact to a pixel
        ((1, 64, 64), 1.5, 1.0, 0.9),  # the quick preset's frames
    ],
)
def test_locator_finds_paddle_and_ball_where_the_ram_says(episode, shape, paddle_tol, ball_tol, found):
    frames, truth = episode
    loc = O.locate(B.resize_frames(frames, shape))
    searched = truth.ball_in_play & truth.ball_y.between(O.BALL_ROWS[0] + 2, O.BALL_ROWS[1] - 3)
    assert searched.sum() > 200  # the sample does show a ball in flight
    assert (loc.paddle_x - truth.paddle_x).abs().median() <= paddle_tol
    assert loc.ball_found[searched].mean() >= found
    err = np.hypot(loc.ball_x - truth.ball_x, loc.ball_y - truth.ball_y)[searched & loc.ball_found]
    assert err.quantile(0.9) <= ball_tol
    assert not (loc.ball_found & ~truth.ball_in_play).any()  # never a ball where there is none


def test_position_error_is_zero_for_a_perfect_prediction_and_large_for_copying_the_last_frame(episode):
    frames = B.resize_frames(episode[0], (1, 64, 64))
    perfect = O.position_errors(frames[1:], frames[1:])
    assert (perfect["paddle_error"].dropna() == 0).all() and (perfect["ball_error"].dropna() == 0).all()
    assert perfect["ball_found"].equals(perfect["ball_in_true"])
    by_h = {h: O.position_errors(frames[:-h], frames[h:])["ball_error"].mean() for h in (1, 5)}
    assert by_h[1] > 3.0 and by_h[5] > 2 * by_h[1]  # the ball moves several pixels a step
    blank = O.position_errors(np.zeros_like(frames), frames)
    assert not blank["ball_found"].any() and blank["ball_in_true"].mean() > 0.5


@pytest.mark.parametrize("shape", [(1, 210, 160), (1, 64, 64)])
def test_copying_the_last_frame_does_not_find_a_moving_ball(episode, shape):
    """A ball counts as found only within FOUND_WITHIN native pixels of the true one: copying the last frame
    shows a ball (the old count found it) but, at h >= 3, almost never where the ball now is."""
    frames = B.resize_frames(episode[0], shape)
    for h in (3, 5, 10):
        copy = O.position_errors(frames[:-h], frames[h:])
        balls = copy["ball_in_true"]
        assert copy["ball_shown"][balls].mean() > 0.8  # a ball is shown: the input frame's
        assert copy["ball_found"][balls].mean() <= 0.05, h
    perfect = O.position_errors(frames, frames)
    assert perfect["ball_found"].equals(perfect["ball_in_true"])
