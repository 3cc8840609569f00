"""Read a psdem .pvd collection and its .vtp files with VTK's own XML readers and print what
they hold as JSON (for tests/outputs.rs): per data set its timestep, part, name, cell types,
points, connectivity, point, cell and field data."""

import json
import os
import sys
import xml.etree.ElementTree as ET

from vtkmodules.vtkIOXML import vtkXMLPolyDataReader


def arrays(data):
    out = {}
    for a in range(data.GetNumberOfArrays()):
        arr = data.GetAbstractArray(a)
        comps = arr.GetNumberOfComponents()
        values = [
            [arr.GetComponent(t, c) for c in range(comps)] if comps > 1 else arr.GetComponent(t, 0)
            for t in range(arr.GetNumberOfTuples())
        ]
        out[arr.GetName()] = {"type": arr.GetDataTypeAsString(), "values": values}
    return out


def read(path):
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(path)
    reader.Update()
    if reader.GetErrorCode() != 0:
        raise SystemExit(f"VTK could not read {path}")
    poly = reader.GetOutput()
    cells = []
    for c in range(poly.GetNumberOfCells()):
        ids = poly.GetCell(c).GetPointIds()
        cells.append([poly.GetCellType(c), [ids.GetId(k) for k in range(ids.GetNumberOfIds())]])
    points = [list(poly.GetPoint(p)) for p in range(poly.GetNumberOfPoints())]
    return {
        "points": points,
        "verts": poly.GetNumberOfVerts(),
        "lines": poly.GetNumberOfLines(),
        "cells": cells,
        "point_data": arrays(poly.GetPointData()),
        "cell_data": arrays(poly.GetCellData()),
        "field_data": arrays(poly.GetFieldData()),
    }


def main():
    pvd = sys.argv[1]
    base = os.path.dirname(pvd)
    root = ET.parse(pvd).getroot()
    assert root.get("type") == "Collection", root.get("type")
    sets = []
    for ds in root.iter("DataSet"):
        entry = dict(ds.attrib)
        entry["data"] = read(os.path.join(base, ds.get("file")))
        sets.append(entry)
    json.dump(sets, sys.stdout)


main()
