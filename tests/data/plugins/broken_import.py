raise ImportError("this plug-in needs a library that is not installed")
