"""Visual feedback: the camera image with the segmented objects, the pointing ray and the target."""
