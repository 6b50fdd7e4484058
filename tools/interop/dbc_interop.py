"""tools/dbc-interop's checks: dbc/tractor.dbc through tools nobody here wrote.

1. cantools loads the DBC strictly; canmatrix loads it, reads ProtocolType "J1939" and marks
   every 29-bit message as J1939 (VFrameFormat "J1939PG"); SavvyCAN's matchingcriteria
   defaults to 1 (J1939 PGN matching).
2. A capture of a real gateway run (candump -L -x, its own claim, the plant ECUs' claims, the
   null-address requests), plus every data frame of it again from other source addresses:
   cantools without a mask misses the frames from non-default sources ("Unknown frame id");
   with frame_id_mask=0x03FFFF00 (ignore priority and source address) it decodes every frame,
   and a re-addressed frame decodes to exactly the values of its original.
3. Our `decode` names the same message as cantools for every frame.
Exit status 0 only if all hold.
"""
import re
import subprocess
import sys

import canmatrix.formats
import cantools

PGN_MASK = 0x03FFFF00  # J1939-21: keep EDP, DP, PF, PS; drop priority and source address.
OTHER_SOURCES = (0x81, 0xFE, 0x27)
LINE = re.compile(r"^\((\d+\.\d{6})\) (\S+) ([0-9A-F]{8})#([0-9A-F]*)(?: [RT])?$")


def fail(msg):
    print(f"dbc-interop: FAILED: {msg}")
    sys.exit(1)


def main():
    dbc_path, capture_path, decode_bin = sys.argv[1:4]
    strict = cantools.database.load_file(dbc_path, strict=True)
    n_sig = sum(len(m.signals) for m in strict.messages)
    print(f"cantools {cantools.__version__}: strict load, {len(strict.messages)} messages, {n_sig} signals")

    cm = canmatrix.formats.loadp_flat(dbc_path)
    if cm.attributes.get("ProtocolType") != "J1939":
        fail(f"canmatrix: ProtocolType is {cm.attributes.get('ProtocolType')!r}, not 'J1939'")
    ext = [f for f in cm.frames if f.arbitration_id.extended]
    not_j1939 = [f.name for f in ext if not f.is_j1939]
    if not ext or not_j1939:
        fail(f"canmatrix: not marked J1939: {not_j1939} (of {len(ext)} 29-bit messages)")
    mc = cm.global_defines.get("matchingcriteria")
    if mc is None or str(mc.defaultValue) != "1":
        fail("SavvyCAN: no BA_DEF_DEF_ \"matchingcriteria\" 1 (J1939 PGN matching)")
    print(f"canmatrix {canmatrix.__version__}: ProtocolType J1939, all {len(ext)} 29-bit messages is_j1939; "
          "SavvyCAN matchingcriteria = 1 (J1939)")

    frames = []
    with open(capture_path) as f:
        for line in f:
            m = LINE.match(line.strip())
            if m:
                frames.append((m.group(3), m.group(4)))
    if len(frames) < 100:
        fail(f"capture {capture_path}: only {len(frames)} 29-bit data frames")
    # Every frame again from other source addresses (same PGN, same data).
    readdressed = []
    for i, (idh, data) in enumerate(frames):
        sa = OTHER_SOURCES[i % len(OTHER_SOURCES)]
        readdressed.append((f"{(int(idh, 16) & ~0xFF) | sa:08X}", data, (idh, data)))

    exact = cantools.database.load_file(dbc_path)
    masked = cantools.database.load_file(dbc_path, frame_id_mask=PGN_MASK)
    unknown_exact = 0
    for idh, data in frames + [(i, d) for i, d, _ in readdressed]:
        try:
            exact.get_message_by_frame_id(int(idh, 16))
        except KeyError:
            unknown_exact += 1
    names = {}
    for idh, data in frames + [(i, d) for i, d, _ in readdressed]:
        try:
            # decode_message looks up the exact id; get_message_by_frame_id applies the mask.
            msg = masked.get_message_by_frame_id(int(idh, 16))
            msg.decode(bytes.fromhex(data), decode_choices=False)
        except KeyError:
            fail(f"cantools with frame_id_mask=0x{PGN_MASK:08X}: unknown frame id {idh}")
        names[(idh, data)] = msg.name
    for idh, data, orig in readdressed:
        a = masked.get_message_by_frame_id(int(idh, 16)).decode(bytes.fromhex(data), decode_choices=False)
        b = masked.get_message_by_frame_id(int(orig[0], 16)).decode(bytes.fromhex(orig[1]), decode_choices=False)
        if a != b:
            fail(f"{idh}#{data} decodes to {a}, its original {orig[0]} to {b}")
    total = len(frames) + len(readdressed)
    if unknown_exact == 0:
        fail("no frame from a non-default source address: the mask was not exercised")
    print(f"capture: {len(frames)} frames + {len(readdressed)} re-addressed from "
          f"{', '.join(f'0x{s:02X}' for s in OTHER_SOURCES)}; cantools by exact id: "
          f"{unknown_exact} of {total} unknown; with frame_id_mask=0x{PGN_MASK:08X}: all {total} decode, "
          "re-addressed equal to their originals")

    # Our decode names the same message for every frame.
    text = "".join(f"({k // 1000}.{k % 1000:06d}) vcan0 {i}#{d}\n"
                   for k, (i, d) in enumerate(frames + [(i, d) for i, d, _ in readdressed]))
    out = subprocess.run([decode_bin, "-", "--strict"], input=text, capture_output=True, text=True)
    if out.returncode != 0:
        fail(f"decode --strict exited {out.returncode}: {out.stderr[-500:]}")
    ours = [ln.split()[3] for ln in out.stdout.splitlines() if ln.strip()]
    theirs = [names[(i, d)] for i, d in frames + [(i, d) for i, d, _ in readdressed]]
    if ours != theirs:
        diff = next(k for k, (a, b) in enumerate(zip(ours, theirs)) if a != b) if len(ours) == len(theirs) else None
        fail(f"decode and cantools disagree (first at frame {diff}; {len(ours)} vs {len(theirs)} lines)")
    print(f"decode: the same message as cantools for all {total} frames")
    print("dbc-interop: OK")


if __name__ == "__main__":
    main()
