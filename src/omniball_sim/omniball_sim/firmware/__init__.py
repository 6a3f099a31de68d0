"""The emulated drive's firmware: CiA 301 services, the CiA 402 device, its objects and errors."""
