"""Rebuild lie_learn 0.0.2 (escnn's import-time dependency) against numpy 2.

The published wheels pin ``numpy<2`` and ship extension modules compiled against numpy 1.x, while lerobot needs
numpy 2. This takes the ``.pyx`` sources out of the published wheel, drops the removed ``np.int`` alias, compiles
them with Cython 3 against the installed numpy and writes a wheel ``lie_learn-0.0.2+np2`` without the pin.

Usage: python scripts/build_lie_learn.py WHEELHOUSE   (prints the path of the built wheel)
"""

import glob
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

SETUP_PY = '''
import numpy
from Cython.Build import cythonize
from setuptools import Extension, find_packages, setup

sources = {sources!r}
extensions = [Extension(s[:-4].replace("/", "."), [s], include_dirs=[numpy.get_include()]) for s in sources]
setup(
    name="lie_learn",
    version="0.0.2+np2",
    packages=find_packages(),
    package_data={{"": ["*.npy"]}},  # the Pinchon-Hoggan J matrices
    # The sources are Python 2 era Cython (print statements): compile them as such.
    ext_modules=cythonize(extensions, language_level=2, quiet=True),
    install_requires=["numpy>=2", "scipy", "requests"],
)
'''


def main() -> None:
    wheelhouse = Path(sys.argv[1]).resolve()
    wheelhouse.mkdir(parents=True, exist_ok=True)
    built = sorted(wheelhouse.glob("lie_learn-0.0.2+np2-*.whl"))
    if built:
        print(built[-1])
        return
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        subprocess.run(
            [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:", "lie_learn==0.0.2",
             "-d", str(tmp / "dl")],
            check=True, stdout=subprocess.DEVNULL,
        )
        src = tmp / "src"
        with zipfile.ZipFile(next((tmp / "dl").glob("*.whl"))) as wheel:
            wheel.extractall(src)
        for path in glob.glob(str(src / "*.dist-info")) + glob.glob(str(src / "*.libs")):
            shutil.rmtree(path)
        for pattern in ("**/*.so", "**/*.c"):
            for path in src.glob(pattern):
                path.unlink()
        # numpy 2 removed the ``np.int`` alias (and Cython 3's numpy declarations the ``np.int_t`` typedef).
        for path in list(src.rglob("*.pyx")) + list(src.rglob("*.py")):
            text = path.read_text()
            fixed = re.sub(r"\bnp\.int\b(?!\d|_)", "np.int64", text).replace("np.int_t", "np.int64_t")
            if fixed != text:
                path.write_text(fixed)
        sources = sorted(str(p.relative_to(src)) for p in src.rglob("*.pyx"))
        (src / "setup.py").write_text(SETUP_PY.format(sources=sources))
        subprocess.run(
            [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheelhouse),
             str(src)],
            check=True, stdout=subprocess.DEVNULL,
        )
    print(next(wheelhouse.glob("lie_learn-0.0.2+np2-*.whl")))


if __name__ == "__main__":
    main()
