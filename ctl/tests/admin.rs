//! The admin subcommands on the real binary: list, info, load, pack, reset, selftest,
//! --json, exit codes, and the errors a user meets (no board, no permission, memlock limit
//! too low, a bitstream for another FPGA part, a corrupt or truncated one, an unknown
//! device spec).

use std::os::unix::fs::{PermissionsExt, symlink};
use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::Command;
use progrape_bitstreams::pgb::{Bitstream, BuildOptions};
use progrape_bitstreams::xilinx::BitFile;

const BIN: &str = env!("CARGO_BIN_EXE_progrape-ctl");

fn ctl() -> Command {
    let mut c = Command::new(BIN);
    // The tests choose their device; a PROGRAPE_DEVICE of the caller must not leak in.
    c.env_remove("PROGRAPE_DEVICE")
        .env_remove("PROGRAPE_SYSFS_ROOT")
        .env_remove("PROGRAPE_VFIO_DIR")
        .env_remove("PROGRAPE_MOCK_FAULT");
    c
}

fn run(c: &mut Command) -> (Option<i32>, String, String) {
    let o: Output = c.output().expect("progrape-ctl runs");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn json(out: &str) -> serde_json::Value {
    serde_json::from_str(out).unwrap_or_else(|e| panic!("not JSON ({e}):\n{out}"))
}

/// A world-readable temporary folder (the permission tests run the binary as `nobody`).
fn tmp() -> tempfile::TempDir {
    let d = tempfile::tempdir().expect("tempdir");
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o755)).expect("chmod");
    d
}

/// A fake sysfs tree with one Bioler-3 at `bdf` bound to `driver` in IOMMU group 7, and
/// a VFIO folder whose group node has `mode`.
fn fake_board(root: &Path, bdf: &str, driver: Option<&str>, mode: u32) -> (PathBuf, PathBuf) {
    let sys = root.join("sys");
    let dev = sys.join("bus/pci/devices").join(bdf);
    std::fs::create_dir_all(&dev).expect("mkdir");
    std::fs::write(dev.join("vendor"), "0xffff\n").expect("vendor");
    std::fs::write(dev.join("device"), "0xb003\n").expect("device");
    if let Some(d) = driver {
        symlink(format!("../../../bus/pci/drivers/{d}"), dev.join("driver")).expect("link");
    }
    let g = sys.join("kernel/iommu_groups/7/devices");
    std::fs::create_dir_all(&g).expect("group");
    symlink("../../../../kernel/iommu_groups/7", dev.join("iommu_group")).expect("link");
    symlink(&dev, g.join(bdf)).expect("link");
    let vfio = root.join("vfio");
    std::fs::create_dir_all(&vfio).expect("vfio dir");
    std::fs::write(vfio.join("7"), "").expect("node");
    std::fs::write(vfio.join("vfio"), "").expect("container node");
    std::fs::set_permissions(vfio.join("7"), std::fs::Permissions::from_mode(mode)).expect("chmod");
    for p in walk(root) {
        let m = if p.is_dir() { 0o755 } else { 0o644 };
        if p != vfio.join("7") && !p.is_symlink() {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(m)).expect("chmod");
        }
    }
    (sys, vfio)
}

fn walk(p: &Path) -> Vec<PathBuf> {
    let mut out = vec![p.to_path_buf()];
    if p.is_dir() && !p.is_symlink() {
        for e in std::fs::read_dir(p).expect("read_dir") {
            out.extend(walk(&e.expect("entry").path()));
        }
    }
    out
}

/// The binary as an ordinary user: as root, through `setpriv` as `nobody` (no
/// CAP_IPC_LOCK, no access past file modes); otherwise as is. `None` when root and
/// setpriv is missing (the caller skips, loudly; under CI=true it fails).
fn as_user(prefix: &[&str]) -> Option<Command> {
    let root = nix::unistd::geteuid().is_root();
    let mut argv: Vec<String> = prefix.iter().map(|s| s.to_string()).collect();
    if root {
        if which("setpriv").is_none() {
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "setpriv (util-linux) is needed under CI"
            );
            eprintln!(
                "SKIPPED: setpriv (util-linux) missing: the permission checks need it as root"
            );
            return None;
        }
        argv.extend(
            [
                "setpriv",
                "--reuid=65534",
                "--regid=65534",
                "--clear-groups",
                "--",
            ]
            .map(String::from),
        );
    }
    argv.push(BIN.to_string());
    let mut c = Command::new(&argv[0]);
    c.args(&argv[1..])
        .env_remove("PROGRAPE_DEVICE")
        .env_remove("PROGRAPE_SYSFS_ROOT")
        .env_remove("PROGRAPE_VFIO_DIR");
    Some(c)
}

fn which(tool: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(tool))
            .find(|f| f.is_file())
    })
}

#[test]
fn list_json_and_table() {
    let d = tmp();
    let (sys, vfio) = fake_board(d.path(), "0000:03:00.0", Some("vfio-pci"), 0o666);
    let (code, out, err) = run(ctl()
        .env("PROGRAPE_SYSFS_ROOT", &sys)
        .env("PROGRAPE_VFIO_DIR", &vfio)
        .args(["list", "--json"]));
    assert_eq!(code, Some(0), "{err}");
    let v = json(&out);
    assert_eq!(v["schema"], "progrape-ctl/1");
    assert_eq!(v["command"], "list");
    let b = &v["boards"][0];
    assert_eq!(b["address"], "0000:03:00.0");
    assert_eq!(b["vendor"], "ffff");
    assert_eq!(b["iommu_group"], 7);
    assert_eq!(b["driver"], "vfio-pci");
    assert_eq!(v["mock"]["available"], true);
    // Not bound to vfio-pci: not openable, and the reason says how to bind it.
    let d2 = tmp();
    let (sys2, vfio2) = fake_board(d2.path(), "0000:04:00.0", Some("some_driver"), 0o666);
    let (code, out, err) = run(ctl()
        .env("PROGRAPE_SYSFS_ROOT", &sys2)
        .env("PROGRAPE_VFIO_DIR", &vfio2)
        .arg("list"));
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("0000:04:00.0"), "{out}");
    assert!(out.contains(" no "), "{out}");
    assert!(out.contains("vfio-pci"), "{out}");
}

#[test]
fn no_permission_names_the_group_and_the_udev_rule() {
    let d = tmp();
    let (sys, vfio) = fake_board(d.path(), "0000:03:00.0", Some("vfio-pci"), 0o000);
    let Some(mut c) = as_user(&[]) else { return };
    let (code, out, err) = run(c
        .env("PROGRAPE_SYSFS_ROOT", &sys)
        .env("PROGRAPE_VFIO_DIR", &vfio)
        .args(["--device", "0000:03:00.0", "info"]));
    assert_eq!(code, Some(2), "{out}\n{err}");
    for want in [
        "no permission",
        "group `progrape`",
        "70-progrape.rules",
        "usermod -aG progrape",
    ] {
        assert!(err.contains(want), "`{want}` not in: {err}");
    }
    // list says the same per board.
    let Some(mut c) = as_user(&[]) else { return };
    let (code, out, _) = run(c
        .env("PROGRAPE_SYSFS_ROOT", &sys)
        .env("PROGRAPE_VFIO_DIR", &vfio)
        .args(["list", "--json"]));
    assert_eq!(code, Some(0));
    let v = json(&out);
    assert_eq!(v["boards"][0]["openable"], false);
    assert!(
        v["boards"][0]["why_not"]
            .as_str()
            .is_some_and(|w| w.contains("progrape")),
        "{v}"
    );
}

#[test]
fn memlock_too_low_gives_the_limit_and_how_to_raise_it() {
    if which("prlimit").is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "prlimit needed under CI"
        );
        eprintln!("SKIPPED: prlimit (util-linux) missing");
        return;
    }
    let d = tmp();
    let (sys, vfio) = fake_board(d.path(), "0000:03:00.0", Some("vfio-pci"), 0o666);
    let Some(mut c) = as_user(&["prlimit", "--memlock=65536:65536", "--"]) else {
        return;
    };
    let (code, out, err) = run(c
        .env("PROGRAPE_SYSFS_ROOT", &sys)
        .env("PROGRAPE_VFIO_DIR", &vfio)
        .args(["--device", "vfio:0000:03:00.0", "reset"]));
    assert_eq!(code, Some(2), "{out}\n{err}");
    for want in [
        "memlock limit",
        "64 KiB",
        "1024 KiB",
        "ulimit -l 1024",
        "limits.d",
    ] {
        assert!(err.contains(want), "`{want}` not in: {err}");
    }
}

#[test]
fn no_board_is_a_setup_error_naming_the_udev_rule() {
    let d = tmp();
    std::fs::create_dir_all(d.path().join("bus/pci/devices")).expect("empty tree");
    let (code, _, err) =
        run(ctl()
            .env("PROGRAPE_SYSFS_ROOT", d.path())
            .args(["bench", "--no-mock", "-n", "8"]));
    assert_eq!(code, Some(2), "{err}");
    for want in [
        "no Bioler-3 board could be opened",
        "--target mock",
        "group `progrape`",
        "70-progrape.rules",
    ] {
        assert!(err.contains(want), "`{want}` not in: {err}");
    }
    // A PCI address with nothing behind it.
    let (code, _, err) =
        run(ctl()
            .env("PROGRAPE_SYSFS_ROOT", d.path())
            .args(["--device", "0000:7f:1f.7", "info"]));
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("0000:7f:1f.7") && err.contains("progrape-ctl list"),
        "{err}"
    );
}

#[test]
fn unknown_device_spec_from_the_flag_or_the_environment() {
    for mut c in [
        {
            let mut c = ctl();
            c.args(["--device", "bogus", "info"]);
            c
        },
        {
            let mut c = ctl();
            c.env("PROGRAPE_DEVICE", "pci:zz").arg("list");
            c
        },
        {
            let mut c = ctl();
            c.args(["--device", "vfio:0000:zz:00.0", "info"]);
            c
        },
    ] {
        let (code, _, err) = run(&mut c);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("device spec `"), "{err}");
        assert!(err.contains("give one of auto, mock, mock:K"), "{err}");
    }
    // Specs of the runtime that are not one board are refused with what to use instead.
    for (spec, says) in [
        ("emulator", "is not a board"),
        ("native", "bench --backend"),
        ("mock:3", "names 3 boards"),
    ] {
        let (code, _, err) = run(ctl().args(["--device", spec, "info"]));
        assert_eq!(code, Some(2), "{spec}: {err}");
        assert!(err.contains(says), "{spec}: {err}");
    }
    // A good spec from the environment is used.
    let (code, out, err) = run(ctl()
        .env("PROGRAPE_DEVICE", "mock")
        .args(["info", "--json"]));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        json(&out)["device"]
            .as_str()
            .is_some_and(|d| d.contains("mock")),
        "{out}"
    );
}

#[test]
fn info_load_reset_selftest_on_the_mock() {
    let (code, out, err) = run(ctl().args([
        "--device",
        "mock",
        "info",
        "--pipeline",
        "sph_density",
        "--json",
    ]));
    assert_eq!(code, Some(0), "{err}");
    let v = json(&out);
    assert_eq!(v["clock_khz"], 133_333);
    assert_eq!(v["version"], "2.0");
    // The PIO burst path: the mock has no bus and says what its model charges.
    assert!(
        v["pio_burst"]
            .as_str()
            .is_some_and(|p| p.contains("software device") && p.contains("-byte stores")),
        "{v}"
    );
    let chips = v["chips"].as_array().expect("chips");
    assert_eq!(chips.len(), 4);
    for c in chips {
        assert_eq!(c["pipeline"], "sph_density");
        assert_eq!(c["pipelines"], 2);
        assert_eq!(c["jmem_depth"], 16384);
    }
    assert!(
        v["interface"]
            .as_str()
            .is_some_and(|i| i.contains("name\tsph_density"))
    );
    assert!(
        v["fpga_parts"]["compute"]
            .as_str()
            .is_some_and(|p| p.contains("2vp70"))
    );

    let (code, out, err) = run(ctl().args(["--device", "mock", "load", "gravity_lns17"]));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.contains("loaded gravity_lns17 into all four chips"),
        "{out}"
    );
    assert!(
        out.lines()
            .filter(|l| l.contains("gravity_lns17") && l.contains("16384"))
            .count()
            == 4,
        "{out}"
    );

    let (code, out, err) = run(ctl().args(["--device", "mock", "reset", "--board"]));
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("reset the board"), "{out}");

    let (code, out, err) = run(ctl().args(["--device", "mock", "selftest", "--json"]));
    assert_eq!(code, Some(0), "{out}\n{err}");
    let v = json(&out);
    assert_eq!(v["ok"], true);
    let rows = v["pipelines"].as_array().expect("rows");
    assert_eq!(rows.len(), progrape::SHIPPED.len());
    for r in rows {
        assert!(r["difference"].is_null(), "{r}");
        assert!(r["values"].as_u64().is_some_and(|n| n >= 160), "{r}");
    }
}

/// A `.bit` file for `part` whose data field is `data`.
fn bit_file(part: &str, data: &[u8]) -> Vec<u8> {
    BitFile {
        design: "gravity_g5;UserID=0xFFFFFFFF",
        part,
        date: "2026/12/17",
        time: "09:00:00",
        payload: data,
    }
    .to_bytes()
    .expect("a .bit")
}

fn config_data() -> Vec<u8> {
    let mut d = vec![0xFF; 32];
    d.extend_from_slice(&[0xAA, 0x99, 0x55, 0x66]);
    d.extend_from_slice(&[0x30, 0x00, 0x80, 0x01, 0x00, 0x00, 0x00, 0x07]);
    d
}

fn pgdl() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../bitstreams/pgdl/gravity_g5.pgdl")
}

#[test]
fn pack_wraps_a_bit_file_and_the_result_loads() {
    let d = tmp();
    let bit = d.path().join("g5.bit");
    std::fs::write(&bit, bit_file("2vp70ff1517", &config_data())).expect("write");
    let out_pgb = d.path().join("g5.pgb");
    let (code, out, err) = run(ctl().args([
        "pack",
        "--json",
        "--pgdl",
        pgdl().to_str().unwrap(),
        "--bit",
        bit.to_str().unwrap(),
        "-o",
        out_pgb.to_str().unwrap(),
        "--design-id",
        "0x1234567812345678",
    ]));
    assert_eq!(code, Some(0), "{err}");
    let v = json(&out);
    assert_eq!(v["pipeline"], "gravity_g5");
    assert_eq!(v["design_id"], "0x1234567812345678");
    let b = Bitstream::parse(&std::fs::read(&out_pgb).expect("read")).expect("a valid container");
    assert_eq!(
        b.xilinx_bytes(),
        Some(bit_file("2vp70ff1517", &config_data()).as_slice())
    );
    assert!(b.mock().is_some());
    // It loads on the mock (its mock payload), and info names it.
    let (code, out, err) = run(ctl().args(["--device", "mock", "load", out_pgb.to_str().unwrap()]));
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("0x1234567812345678"), "{out}");
    // No overwrite without --force.
    let (code, _, err) = run(ctl().args([
        "pack",
        "--pgdl",
        pgdl().to_str().unwrap(),
        "--bit",
        bit.to_str().unwrap(),
        "-o",
        out_pgb.to_str().unwrap(),
    ]));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--force"), "{err}");
}

#[test]
fn pack_refuses_bad_bitstreams_naming_the_field() {
    let d = tmp();
    let good = bit_file("2vp70ff1517", &config_data());
    let mut short_data = config_data();
    short_data.pop();
    let cases: Vec<(&str, Vec<u8>, Vec<&str>)> = vec![
        (
            "other-part",
            bit_file("3s500efg320", &config_data()),
            vec!["part name (field 'b')", "3s500efg320", "2vp70ff1517"],
        ),
        (
            "truncated",
            good[..good.len() - 5].to_vec(),
            vec!["truncated", "data length"],
        ),
        (
            "header-cut",
            good[..20].to_vec(),
            vec!["truncated", "field"],
        ),
        (
            "no-sync",
            bit_file("2vp70ff1517", &[0xFF; 64]),
            vec!["field 'e'", "sync word"],
        ),
        (
            "not-words",
            bit_file("2vp70ff1517", &short_data),
            vec!["field 'e'", "32-bit"],
        ),
        (
            "garbage",
            b"hello, this is not a bitstream".to_vec(),
            vec!["not a Xilinx .bit file"],
        ),
    ];
    for (name, bytes, wants) in cases {
        let bit = d.path().join(format!("{name}.bit"));
        std::fs::write(&bit, bytes).expect("write");
        let out = d.path().join(format!("{name}.pgb"));
        let (code, _, err) = run(ctl().args([
            "pack",
            "--pgdl",
            pgdl().to_str().unwrap(),
            "--bit",
            bit.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]));
        assert_eq!(code, Some(3), "{name}: {err}");
        for w in wants {
            assert!(err.contains(w), "{name}: `{w}` not in {err}");
        }
        assert!(!out.exists(), "{name}: nothing is written");
    }
    // A PGDL that does not check.
    let bad = d.path().join("broken.pgdl");
    std::fs::write(
        &bad,
        "/NPIPE 2;\n/MEM xj[3] <= x[] : fix(32);\nthis is not pgdl\n",
    )
    .expect("write");
    let bit = d.path().join("ok.bit");
    std::fs::write(&bit, &good).expect("write");
    let (code, _, err) = run(ctl().args([
        "pack",
        "--pgdl",
        bad.to_str().unwrap(),
        "--bit",
        bit.to_str().unwrap(),
        "-o",
        d.path().join("x.pgb").to_str().unwrap(),
    ]));
    assert_eq!(code, Some(3), "{err}");
    assert!(
        err.contains("broken.pgdl") && err.contains("does not build"),
        "{err}"
    );
}

#[test]
fn load_refuses_corrupt_truncated_and_foreign_containers() {
    let d = tmp();
    let src = std::fs::read_to_string(pgdl()).expect("pgdl");
    let good = progrape::shipped_bytes("gravity_g5").expect("shipped");
    let mut flipped = good.clone();
    let k = flipped.len() / 2;
    flipped[k] ^= 0x10;
    let foreign = Bitstream::from_pipeline(
        "gravity_g5",
        &src,
        &[],
        &BuildOptions {
            part: "xc3s500e-4fg320".into(),
            ..BuildOptions::default()
        },
    )
    .and_then(|b| b.to_bytes())
    .expect("a container for another part");
    for (name, bytes, want) in [
        ("corrupt", flipped, "checksum"),
        ("truncated", good[..good.len() / 3].to_vec(), "truncated"),
        ("foreign", foreign, "xc3s500e"),
    ] {
        let p = d.path().join(format!("{name}.pgb"));
        std::fs::write(&p, bytes).expect("write");
        let (code, _, err) = run(ctl().args(["--device", "mock", "load", p.to_str().unwrap()]));
        assert_eq!(code, Some(3), "{name}: {err}");
        assert!(
            err.to_lowercase().contains(want),
            "{name}: `{want}` not in {err}"
        );
    }
    let (code, _, err) = run(ctl().args(["--device", "mock", "load", "/nonexistent/x.pgb"]));
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("no such file"), "{err}");
    // --json: the error as a document too.
    let (code, out, _) =
        run(ctl().args(["--device", "mock", "--json", "load", "/nonexistent/x.pgb"]));
    assert_eq!(code, Some(3));
    let v = json(&out);
    assert_eq!(v["ok"], false);
    assert_eq!(v["error"]["exit_code"], 3);
    assert_eq!(v["error"]["kind"], "input");
}

/// `selftest` exits 1 (a check failed) when a chip computes one wrong bit, injected through
/// the mock's fault hook (`PROGRAPE_MOCK_FAULT=wrong-result:C`); a bad hook value is a
/// setup error (exit 2).
#[test]
fn selftest_fails_with_exit_code_1_when_a_chip_computes_wrong() {
    let (code, out, err) = run(ctl().env("PROGRAPE_MOCK_FAULT", "wrong-result:1").args([
        "--device",
        "mock",
        "selftest",
        "--pipeline",
        "gravity_g5",
        "--json",
    ]));
    assert_eq!(code, Some(1), "{out}\n{err}");
    let v = json(&out);
    assert_eq!(v["ok"], false);
    let rows = v["pipelines"].as_array().expect("rows");
    assert!(rows[0]["difference"].is_string(), "{v}");
    assert!(err.contains("not healthy"), "{err}");
    // The text form names the difference too.
    let (code, out, _) = run(ctl().env("PROGRAPE_MOCK_FAULT", "wrong-result:1").args([
        "--device",
        "mock",
        "selftest",
        "--pipeline",
        "gravity_g5",
    ]));
    assert_eq!(code, Some(1));
    assert!(out.contains("DIFFERS"), "{out}");
    // The same command without the fault passes.
    let (code, _, err) =
        run(ctl().args(["--device", "mock", "selftest", "--pipeline", "gravity_g5"]));
    assert_eq!(code, Some(0), "{err}");
    // A value the hook does not know is refused, not ignored.
    let (code, _, err) = run(ctl().env("PROGRAPE_MOCK_FAULT", "wrong-result:9").args([
        "--device",
        "mock",
        "selftest",
        "--pipeline",
        "gravity_g5",
    ]));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("PROGRAPE_MOCK_FAULT"), "{err}");
}
