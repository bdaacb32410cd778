import subprocess
import sys


def test_importing_the_package_and_cli_loads_no_heavy_backend():
    code = ("import sys, nvp_hri, nvp_hri.cli, nvp_hri.planning, nvp_hri.safety, nvp_hri.intent, nvp_hri.posture.pose, nvp_hri.posture.pointing; "
            "heavy = [m for m in ('pybullet', 'sklearn', 'torch', 'PIL', 'mediapipe', 'cv2', 'skimage') if m in sys.modules]; "
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_every_stage_package_imports_on_its_own():
    """Each stage package imports first in a fresh interpreter (no order-dependent circular imports)."""
    import subprocess
    import sys

    stages = ["language", "intent", "perception", "posture", "planning", "safety", "robots", "speech",
              "feedback", "study", "app", "sim", "config", "cli"]
    for stage in stages:
        run = subprocess.run([sys.executable, "-c", f"import nvp_hri.{stage}"], capture_output=True, text=True)
        assert run.returncode == 0, f"import nvp_hri.{stage}: {run.stderr.strip().splitlines()[-1:]}"
