"""``python -m nao_client --config configs/nao-lab.toml``."""

import sys

from nao_client.app import main

sys.exit(main())
