import sys

from services.common.launch import service_main

sys.exit(service_main("people"))
