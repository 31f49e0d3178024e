"""Import open3d, first loading the libusb it links against (not present on minimal machines)."""
from __future__ import annotations

import ctypes
import functools


@functools.lru_cache(maxsize=1)
def open3d():
    """The open3d module (with libusb from the ``libusb-package`` wheel loaded globally first)."""
    try:
        import libusb_package

        path = libusb_package.get_library_path()
        if path is not None:
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    except (ImportError, OSError):
        pass  # a system libusb may still be there
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d
