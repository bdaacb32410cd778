import subprocess
import sys


def test_importing_the_package_and_cli_loads_no_heavy_backend():
    code = ("import sys, nvp_hri, nvp_hri.cli, nvp_hri.planning, nvp_hri.safety, nvp_hri.intent, nvp_hri.posture.pose, nvp_hri.posture.pointing; "
            "heavy = [m for m in ('pybullet', 'sklearn', 'torch', 'PIL', 'mediapipe', 'cv2', 'skimage') if m in sys.modules]; "
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
