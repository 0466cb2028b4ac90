"""STEP (ISO 10303-21, AP214) files of axis-aligned boxes, written for the tests and the benches: each
box its own product (named), as a closed B-rep of six planar faces, in millimetres, metres or inches."""
from __future__ import annotations

import itertools

UNIT = {"mm": "( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )",
        "m": "( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT($,.METRE.) )"}

def step_boxes(boxes: list[tuple[str, tuple, tuple]], unit: str = "mm") -> str:
    """The text of a STEP file of ``boxes``: (name, min corner, max corner), in ``unit``."""
    lines, n = [], [0]
    def e(text):
        n[0] += 1; lines.append(f"#{n[0]}={text};"); return f"#{n[0]}"
    ctx_app = e("APPLICATION_CONTEXT('automotive design')")
    e(f"APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,{ctx_app})")
    pctx = e(f"PRODUCT_CONTEXT('',{ctx_app},'mechanical')")
    pdctx = e(f"PRODUCT_DEFINITION_CONTEXT('part definition',{ctx_app},'design')")
    if unit == "in":
        metre = e("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT($,.METRE.) )")
        exponents = e("DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.)")
        inch = e(f"LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(0.0254),{metre})")
        length = e(f"( CONVERSION_BASED_UNIT('INCH',{inch}) LENGTH_UNIT() NAMED_UNIT({exponents}) )")
    else:
        length = e(UNIT[unit])
    angle = e("( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) )")
    solid = e("( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() )")
    unc = e(f"UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(1.E-07),{length},'distance_accuracy_value','')")
    gctx = e(f"( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT(({unc})) "
             f"GLOBAL_UNIT_ASSIGNED_CONTEXT(({length},{angle},{solid})) REPRESENTATION_CONTEXT('','') )")
    def point(p): return e(f"CARTESIAN_POINT('',({p[0]:.6f},{p[1]:.6f},{p[2]:.6f}))")
    def direction(d): return e(f"DIRECTION('',({d[0]:.1f},{d[1]:.1f},{d[2]:.1f}))")
    for name, lo, hi in boxes:
        corners = {c: tuple(hi[k] if c[k] else lo[k] for k in range(3)) for c in itertools.product((0, 1), repeat=3)}
        vertex = {c: e(f"VERTEX_POINT('',{point(p)})") for c, p in corners.items()}
        edges = {}
        for a in corners:
            for k in range(3):
                if a[k] == 0:
                    b = tuple(1 if i == k else a[i] for i in range(3))
                    d = [0, 0, 0]; d[k] = 1
                    vec = e(f"VECTOR('',{direction(d)},{hi[k]-lo[k]:.6f})")
                    line = e(f"LINE('',{point(corners[a])},{vec})")
                    edges[(a, b)] = e(f"EDGE_CURVE('',{vertex[a]},{vertex[b]},{line},.T.)")
        faces = []
        for k in range(3):
            for side in (0, 1):
                quad = [c for c in corners if c[k] == side]
                # order the 4 corners counterclockwise seen from outside
                u, v = [i for i in range(3) if i != k]
                ring = [None] * 4
                for c in quad:
                    ring[{(0, 0): 0, (1, 0): 1, (1, 1): 2, (0, 1): 3}[(c[u], c[v])]] = c
                normal = [0, 0, 0]; normal[k] = 1 if side else -1
                # (u, v, k) right-handed? if not, reverse
                right_handed = (u, v, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
                if right_handed != bool(side):
                    ring = ring[::-1]
                oriented = []
                for a, b in zip(ring, ring[1:] + ring[:1]):
                    if (a, b) in edges:
                        oriented.append(e(f"ORIENTED_EDGE('',*,*,{edges[(a, b)]},.T.)"))
                    else:
                        oriented.append(e(f"ORIENTED_EDGE('',*,*,{edges[(b, a)]},.F.)"))
                loop = e(f"EDGE_LOOP('',({','.join(oriented)}))")
                bound = e(f"FACE_OUTER_BOUND('',{loop},.T.)")
                ref = [1, 0, 0] if k != 0 else [0, 1, 0]
                placement = e(f"AXIS2_PLACEMENT_3D('',{point(corners[ring[0]])},{direction(normal)},{direction(ref)})")
                plane = e(f"PLANE('',{placement})")
                faces.append(e(f"ADVANCED_FACE('',({bound}),{plane},.T.)"))
        shell = e(f"CLOSED_SHELL('',({','.join(faces)}))")
        brep = e(f"MANIFOLD_SOLID_BREP('{name}',{shell})")
        origin = e(f"AXIS2_PLACEMENT_3D('',{point((0, 0, 0))},{direction((0, 0, 1))},{direction((1, 0, 0))})")
        shape = e(f"ADVANCED_BREP_SHAPE_REPRESENTATION('',({brep},{origin}),{gctx})")
        product = e(f"PRODUCT('{name}','{name}','',({pctx}))")
        formation = e(f"PRODUCT_DEFINITION_FORMATION('','',{product})")
        definition = e(f"PRODUCT_DEFINITION('design','',{formation},{pdctx})")
        pds = e(f"PRODUCT_DEFINITION_SHAPE('','',{definition})")
        e(f"SHAPE_DEFINITION_REPRESENTATION({pds},{shape})")
    header = ("ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION(('Vantage test part'),'2;1');\n"
              "FILE_NAME('part.step','2026-01-01T00:00:00',(''),(''),'','','');\n"
              "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\nDATA;\n")
    return header + "\n".join(lines) + "\nENDSEC;\nEND-ISO-10303-21;\n"
