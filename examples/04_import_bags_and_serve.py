"""Import ROS 2 bags of a 3D pick and place (recorded here by the project's simulated demonstrator)
and serve them in the workbench. Open the printed address; Ctrl-C stops the server.

    python examples/04_import_bags_and_serve.py

With ``WORKBENCH_EXAMPLE_HEADLESS=1`` the server is built on a free port and stopped at once.
"""

import os
import tempfile
import time
from pathlib import Path

import viser

from workbench import io
from workbench.server.app import WorkbenchApp
from workbench.session import Session
from workbench.tasks import pick_place

headless = os.environ.get("WORKBENCH_EXAMPLE_HEADLESS") == "1"
with tempfile.TemporaryDirectory() as folder:
    recordings = pick_place.generate(3, seed=0, noise=pick_place.DEFAULT_NOISE)
    bags = pick_place.write_recordings(Path(folder) / "bags", recordings)
    demoset = io.import_bags(bags, tool=pick_place.TOOL, frames=pick_place.FRAMES)
    dataset = io.save_dataset(Path(folder) / "pick.npz", demoset)
    print(f"imported {len(bags)} bags: {demoset.n_demos} demonstrations, "
          f"frames {', '.join(demoset.frame_names)}")

    server = viser.ViserServer(host="127.0.0.1", port=0 if headless else 8080, verbose=False)
    app = WorkbenchApp(server, make_session=lambda: Session(dataset=dataset))
    print(f"serving on http://127.0.0.1:{server.get_port()}")
    try:
        while not headless:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        server.stop()
