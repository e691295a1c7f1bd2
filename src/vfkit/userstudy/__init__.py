"""The live user study (``vfkit study --live``): the protocol file, a participant's session
on disk, the trial recorder of the demo's control loop, the page and the analysis
(docs/user-study.md)."""
