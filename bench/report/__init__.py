"""Stage 3, presentation: the thesis figures, gait filmstrips and the PDF report."""
