//! Writers: extended XYZ and legacy VTK read back by small independent parsers (every
//! number must round-trip bit for bit), CSV header and rows (in memory and to a file),
//! input errors.

use std::io::ErrorKind;

use mrfluid::glam::DVec3;
use mrfluid::io::{write_vtk, write_xyz, CsvWriter, Frame};
use mrfluid::rng::Rng;
use mrfluid::SimBox;

struct Data {
    pos: Vec<DVec3>,
    radii: Vec<f64>,
    moments: Vec<DVec3>,
    vel: Vec<DVec3>,
    forces: Vec<DVec3>,
}

/// 3 magnetic, 2 non-magnetic mobile, 2 fixed particles with awkward numbers.
fn data() -> Data {
    let mut rng = Rng::new(1);
    let mut v = |s: f64| DVec3::new(rng.range(-s, s), rng.range(-s, s), rng.range(-s, s));
    Data {
        pos: (0..7).map(|_| v(1e-5)).collect(),
        radii: vec![
            0.5e-6,
            0.5e-6,
            0.45e-6,
            0.3e-6,
            1.0 / 3.0 * 1e-6,
            0.5e-6,
            0.5e-6,
        ],
        moments: (0..3).map(|_| v(1e-13)).collect(),
        vel: (0..5).map(|_| v(1e-3)).collect(),
        forces: (0..7).map(|_| v(1e-7)).collect(),
    }
}

fn vec_at(v: &[DVec3], i: usize) -> DVec3 {
    v.get(i).copied().unwrap_or(DVec3::ZERO)
}

fn parse3(w: &[&str]) -> DVec3 {
    DVec3::new(
        w[0].parse().unwrap(),
        w[1].parse().unwrap(),
        w[2].parse().unwrap(),
    )
}

#[test]
fn xyz_round_trips_every_number() {
    let d = data();
    let b = SimBox::slab(2e-5, 3e-5, -1e-5, 1e-5).unwrap();
    let frame = Frame::new(&d.pos, &d.radii)
        .with_moments(&d.moments)
        .with_velocities(&d.vel)
        .with_forces(&d.forces)
        .with_mobile(5)
        .with_box(&b)
        .with_time(1.25e-6);
    let mut out = Vec::new();
    write_xyz(&mut out, &frame).unwrap();
    // two frames in one file: a trajectory
    write_xyz(&mut out, &frame.with_time(2.5e-6)).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2 * (2 + 7));
    assert_eq!(lines[0], "7");
    let header = lines[1];
    for needle in [
        "Lattice=\"2e-5 0 0 0 3e-5 0 0 0 2e-5\"",
        "Origin=\"0e0 0e0 -1e-5\"",
        "pbc=\"T T F\"",
        "Properties=species:S:1:pos:R:3:radius:R:1:moment:R:3:velo:R:3:force:R:3",
        "Time=1.25e-6",
    ] {
        assert!(header.contains(needle), "{needle} missing in {header}");
    }
    assert!(lines[10].contains("Time=2.5e-6"));
    for i in 0..7 {
        let w: Vec<&str> = lines[2 + i].split_whitespace().collect();
        assert_eq!(w.len(), 1 + 3 + 1 + 3 + 3 + 3, "line {i}");
        let kind = ["M", "M", "M", "N", "N", "W", "W"][i];
        assert_eq!(w[0], kind);
        // shortest round-trip formatting: parsing gives back the same f64, exactly
        assert_eq!(parse3(&w[1..4]), d.pos[i]);
        assert_eq!(w[4].parse::<f64>().unwrap(), d.radii[i]);
        assert_eq!(parse3(&w[5..8]), vec_at(&d.moments, i));
        assert_eq!(parse3(&w[8..11]), vec_at(&d.vel, i));
        assert_eq!(parse3(&w[11..14]), d.forces[i]);
    }
}

#[test]
fn xyz_open_box_and_custom_species() {
    let d = data();
    let species = ["Fe", "Fe", "Fe", "SiO2", "SiO2", "wall", "wall"];
    let frame = Frame::new(&d.pos, &d.radii).with_species(&species);
    let mut out = Vec::new();
    write_xyz(&mut out, &frame).unwrap();
    let text = String::from_utf8(out).unwrap();
    let header = text.lines().nth(1).unwrap();
    assert!(!header.contains("Lattice") && header.contains("pbc=\"F F F\""));
    assert!(header.contains("Time=0e0"));
    let labels: Vec<&str> = text
        .lines()
        .skip(2)
        .map(|l| l.split_whitespace().next().unwrap())
        .collect();
    assert_eq!(labels, species);
    // velocities and forces default to zero
    assert!(text
        .lines()
        .nth(2)
        .unwrap()
        .ends_with(" 0e0 0e0 0e0 0e0 0e0 0e0 0e0 0e0 0e0"));
}

#[test]
fn vtk_sections_round_trip() {
    let d = data();
    let frame = Frame::new(&d.pos, &d.radii)
        .with_moments(&d.moments)
        .with_velocities(&d.vel)
        .with_forces(&d.forces)
        .with_mobile(5)
        .with_time(3e-6);
    let mut out = Vec::new();
    write_vtk(&mut out, &frame).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "# vtk DataFile Version 3.0");
    assert_eq!(lines[2], "ASCII");
    assert_eq!(lines[3], "DATASET POLYDATA");
    let find = |key: &str| {
        lines
            .iter()
            .position(|l| l.starts_with(key))
            .unwrap_or_else(|| panic!("{key} missing"))
    };
    let t = find("TIME 1 1 double");
    assert_eq!(lines[t + 1].parse::<f64>().unwrap(), 3e-6);
    let p = find("POINTS ");
    assert_eq!(lines[p], "POINTS 7 double");
    for i in 0..7 {
        let w: Vec<&str> = lines[p + 1 + i].split_whitespace().collect();
        assert_eq!(parse3(&w), d.pos[i]);
    }
    let v = find("VERTICES ");
    assert_eq!(lines[v], "VERTICES 7 14");
    assert_eq!(lines[v + 7], "1 6");
    assert_eq!(lines[find("POINT_DATA ")], "POINT_DATA 7");
    let r = find("SCALARS radius double 1");
    assert_eq!(lines[r + 1], "LOOKUP_TABLE default");
    for i in 0..7 {
        assert_eq!(lines[r + 2 + i].parse::<f64>().unwrap(), d.radii[i]);
    }
    let k = find("SCALARS kind int 1");
    let kinds: Vec<&str> = lines[k + 2..k + 9].to_vec();
    assert_eq!(kinds, ["0", "0", "0", "1", "1", "2", "2"]);
    for (name, data) in [
        ("VECTORS moment double", &d.moments),
        ("VECTORS velocity double", &d.vel),
        ("VECTORS force double", &d.forces),
    ] {
        let s = find(name);
        for i in 0..7 {
            let w: Vec<&str> = lines[s + 1 + i].split_whitespace().collect();
            assert_eq!(parse3(&w), vec_at(data, i), "{name} {i}");
        }
    }
    // every section is there and nothing else follows the last vector
    assert_eq!(lines.len(), find("VECTORS force double") + 8);
}

#[test]
fn csv_time_series() {
    let mut csv = CsvWriter::new(
        Vec::new(),
        &[("time", "s"), ("mu0 M", "T"), ("iterations", "")],
    )
    .unwrap();
    csv.write_row(&[1e-9, 0.123456789012345, 12.0]).unwrap();
    csv.write_row(&[2e-9, -f64::MIN_POSITIVE, 0.0]).unwrap();
    assert_eq!(
        csv.write_row(&[1.0]).unwrap_err().kind(),
        ErrorKind::InvalidInput
    );
    csv.flush().unwrap();
    let text = String::from_utf8(csv.into_inner()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "time [s],mu0 M [T],iterations");
    assert_eq!(lines.len(), 3, "the rejected row wrote nothing");
    let row: Vec<f64> = lines[1].split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(row, [1e-9, 0.123456789012345, 12.0]);
    let row: Vec<f64> = lines[2].split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(row, [2e-9, -f64::MIN_POSITIVE, 0.0]);
    for bad in [&[("a,b", "s")][..], &[("a", "s\n")][..], &[][..]] {
        assert_eq!(
            CsvWriter::new(Vec::new(), bad).unwrap_err().kind(),
            ErrorKind::InvalidInput
        );
    }
}

#[test]
fn csv_text_records_are_quoted_where_needed() {
    let mut csv = CsvWriter::new(Vec::new(), &[("scene", ""), ("seconds", "s")]).unwrap();
    csv.write_record(&["plain", "1e-3"]).unwrap();
    csv.write_record(&["a \"b\", c", "line\nbreak"]).unwrap();
    assert_eq!(
        csv.write_record(&["one"]).unwrap_err().kind(),
        ErrorKind::InvalidInput
    );
    let text = String::from_utf8(csv.into_inner()).unwrap();
    assert_eq!(
        text,
        "scene,seconds [s]\nplain,1e-3\n\"a \"\"b\"\", c\",\"line\nbreak\"\n"
    );
}

#[test]
fn csv_file_with_composed_header_round_trips_and_names_its_path() {
    let dir = std::env::temp_dir().join(format!("mrfluid_io_csv_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.csv");
    // awkward values: not exactly representable, subnormal-adjacent, extremes
    let rows = [
        [0.1 + 0.2, -1e-300, 0.0],
        [f64::MAX, 1.0 / 3.0, -f64::MIN_POSITIVE],
    ];
    let mut csv = CsvWriter::create(&path, &["a [m]", "b, c [T]", "say \"hi\""]).unwrap();
    for r in &rows {
        csv.write_row(r).unwrap();
    }
    let e = csv.write_row(&[1.0]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidInput);
    let name = path.display().to_string();
    assert!(e.to_string().starts_with(&name), "{e}");
    csv.write_record(&["text", "1e0", "x"]).unwrap();
    csv.flush().unwrap();
    drop(csv);
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "a [m],\"b, c [T]\",\"say \"\"hi\"\"\"");
    assert_eq!(
        lines.len(),
        4,
        "header, two rows, one record; the bad row wrote nothing"
    );
    for (line, row) in lines[1..3].iter().zip(&rows) {
        let back: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        // exact: shortest round-trip formatting parses back to the same bits
        assert_eq!(
            back.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            row.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
    assert_eq!(lines[3], "text,1e0,x");

    // a file that cannot be created: the error names the path
    let missing = dir.join("no_such_dir").join("t.csv");
    let e = CsvWriter::create(&missing, &["x"]).unwrap_err();
    assert!(
        e.to_string().starts_with(&missing.display().to_string()),
        "{e}"
    );
    // an empty header is refused, in memory and for a file
    let none: [&str; 0] = [];
    assert_eq!(
        CsvWriter::with_header(Vec::new(), &none)
            .unwrap_err()
            .kind(),
        ErrorKind::InvalidInput
    );
    assert_eq!(
        CsvWriter::create(&path, &none).unwrap_err().kind(),
        ErrorKind::InvalidInput
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn inconsistent_frames_are_rejected() {
    let d = data();
    let check = |frame: Frame<'_>| {
        let mut out = Vec::new();
        assert_eq!(
            write_xyz(&mut out, &frame).unwrap_err().kind(),
            ErrorKind::InvalidInput
        );
        assert_eq!(
            write_vtk(&mut out, &frame).unwrap_err().kind(),
            ErrorKind::InvalidInput
        );
        assert!(out.is_empty(), "nothing is written before the check");
    };
    check(Frame::new(&d.pos, &d.radii[..6]));
    let too_many = vec![DVec3::ZERO; 8];
    check(Frame::new(&d.pos, &d.radii).with_forces(&too_many));
    check(Frame::new(&d.pos, &d.radii).with_species(&["a"; 6]));
    check(Frame::new(&d.pos, &d.radii).with_species(&["a b", "c", "c", "c", "c", "c", "c"]));
}
