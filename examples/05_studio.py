"""The design studio on a design of your own: open the address it prints (token included) in a browser.

    python examples/05_studio.py
"""

from pathlib import Path

from studio.app import serve

ASSETS = Path(__file__).resolve().parents[1] / "assets"

serve(ASSETS / "tbar_free.json", host="127.0.0.1", port=8080)  # Ctrl-C to stop
