"""The emulated glove, the synthetic subject and its motion: a CyberGlove without hardware."""
