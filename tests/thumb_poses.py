"""Shared by the thumb TM tests: a prompt of the thumb and the hand that was asked to hold it."""

from __future__ import annotations

import numpy as np

from handeyed import hand

J = hand.JOINT_INDEX


def thumb_off_prompt(rng: np.random.Generator, off_deg: float = 6.0):
    """A random thumb prompt (TM flexion 0..40°, abduction 10..50°, MCP and IP 0..30°; the
    rest of the hand flat) and the truth: the prompt with each TM angle ``off_deg`` (σ) off,
    kept in range. Radians, (25,) each."""
    prompt = np.zeros(25)
    prompt[J["thumb_tm_flex"]] = np.radians(rng.uniform(0, 40))
    prompt[J["thumb_tm_abd"]] = np.radians(rng.uniform(10, 50))
    prompt[J["thumb_mcp"]] = np.radians(rng.uniform(0, 30))
    prompt[J["thumb_ip"]] = np.radians(rng.uniform(0, 30))
    truth = prompt.copy()
    truth[J["thumb_tm_flex"]] += np.radians(rng.normal(0, off_deg))
    truth[J["thumb_tm_abd"]] += np.radians(rng.normal(0, off_deg))
    return prompt, hand.clip_to_range(truth)
