"""The synthetic world: an emulated glove, a synthetic camera and a simulated user who share one
true hand, so the whole loop runs, and is scored, without hardware."""
