"""Visualisation: report figures (plots), offscreen rendering (render), the browser demo (demo)."""
