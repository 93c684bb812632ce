# No callbacks (tests, quick experiments).
