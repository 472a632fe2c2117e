"""CI: the wheel holds every tracked file of codegen/ (as rtmhempc/csrc/) and nothing but
``rtmhempc`` (and its dist-info) at the top level."""
import subprocess
import sys
import zipfile

names = zipfile.ZipFile(sys.argv[1]).namelist()
tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
if tops != {"rtmhempc"}:
    sys.exit(f"wheel top level must be only rtmhempc, got {sorted(tops)}")
tracked = subprocess.run(["git", "ls-files", "codegen"], capture_output=True, text=True,
                         check=True).stdout.split()
missing = [f for f in tracked if "rtmhempc/csrc/" + f[len("codegen/"):] not in names]
if missing:
    sys.exit(f"wheel lacks package data: {missing} (see [tool.setuptools.package-data])")
print(f"wheel ok: {len(names)} files, {len(tracked)} C/target files under rtmhempc/csrc/")
