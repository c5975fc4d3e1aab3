import sys

from services.common.source import source_main

sys.exit(source_main("depthcam"))
