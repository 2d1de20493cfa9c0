//! Host-side tests without a VM: sysfs discovery against a fake sysfs tree, the checks
//! `VfioPci::open` makes before touching VFIO, and the messages of the errors a user acts on.

use std::error::Error as _;
use std::fs;
use std::os::unix::fs::symlink;
use std::path::Path;

use progrape_driver::TransportError;
use progrape_driver::sysfs::{self, PciAddress, PciDeviceInfo, ReservedRegion};
use progrape_driver::vfio::{VfioOptions, VfioPci, preflight};

/// Adds a PCI device to a fake sysfs tree under `root`.
fn add_device(root: &Path, bdf: &str, ids: (&str, &str), driver: Option<&str>, group: Option<u32>) {
    let dev = root.join("bus/pci/devices").join(bdf);
    fs::create_dir_all(&dev).expect("fake sysfs");
    fs::write(dev.join("vendor"), format!("{}\n", ids.0)).expect("fake sysfs");
    fs::write(dev.join("device"), format!("{}\n", ids.1)).expect("fake sysfs");
    if let Some(d) = driver {
        symlink(format!("../../../bus/pci/drivers/{d}"), dev.join("driver")).expect("link");
    }
    if let Some(g) = group {
        let gdir = root.join(format!("kernel/iommu_groups/{g}/devices"));
        fs::create_dir_all(&gdir).expect("fake sysfs");
        symlink(
            format!("../../../kernel/iommu_groups/{g}"),
            dev.join("iommu_group"),
        )
        .expect("link");
        symlink(&dev, gdir.join(bdf)).expect("link");
    }
}

fn fake_tree() -> tempfile::TempDir {
    let tmp = tempfile::tempdir().expect("temp dir");
    let root = tmp.path();
    add_device(
        root,
        "0000:03:00.0",
        ("0x1234", "0x11e8"),
        Some("vfio-pci"),
        Some(7),
    );
    add_device(
        root,
        "0000:03:00.1",
        ("0x8086", "0x10d3"),
        Some("e1000e"),
        Some(7),
    );
    add_device(root, "0000:04:00.0", ("0x1234", "0x11e8"), None, Some(9));
    add_device(
        root,
        "0000:05:00.0",
        ("0x10ee", "0x0300"),
        Some("vfio-pci"),
        None,
    );
    fs::write(
        root.join("kernel/iommu_groups/7/reserved_regions"),
        "0x00000000fee00000 0x00000000feefffff msi\n0x0000000000000000 0x0000000000000fff direct\n",
    )
    .expect("fake sysfs");
    tmp
}

fn addr(s: &str) -> PciAddress {
    s.parse().expect("a valid address in the test")
}

#[test]
fn pci_addresses_parse_and_print() {
    let a = addr("0000:03:1f.7");
    assert_eq!((a.domain, a.bus, a.device, a.function), (0, 3, 0x1f, 7));
    assert_eq!(a.to_string(), "0000:03:1f.7");
    assert_eq!(addr("03:00.1").to_string(), "0000:03:00.1");
    for bad in [
        "",
        "0000:03:00",
        "0000:03:20.0",
        "0000:03:00.8",
        "x:03:00.0",
        "1:2:3:4.0",
    ] {
        match bad.parse::<PciAddress>() {
            Err(e @ TransportError::BadPciAddress { .. }) => assert_eq!(
                e.to_string(),
                format!(
                    "`{bad}` is not a PCI address: write it as dddd:bb:dd.f, e.g. 0000:03:00.0"
                )
            ),
            other => panic!("{bad:?} parsed as {other:?}"),
        }
    }
}

#[test]
fn discovery_reads_ids_driver_and_group() {
    let tmp = fake_tree();
    let root = tmp.path();
    let info = PciDeviceInfo::read(root, addr("0000:03:00.0")).expect("device in the fake tree");
    assert_eq!((info.vendor, info.device), (0x1234, 0x11e8));
    assert_eq!(info.driver.as_deref(), Some("vfio-pci"));
    assert_eq!(info.iommu_group, Some(7));
    assert!(info.bound_to_vfio());
    assert_eq!(info.path, root.join("bus/pci/devices/0000:03:00.0"));

    let unbound = PciDeviceInfo::read(root, addr("0000:04:00.0")).expect("device");
    assert_eq!((unbound.driver, unbound.iommu_group), (None, Some(9)));
    let no_iommu = PciDeviceInfo::read(root, addr("0000:05:00.0")).expect("device");
    assert_eq!(no_iommu.iommu_group, None);

    let found = sysfs::find_by_id(root, 0x1234, 0x11e8).expect("scan");
    assert_eq!(found, vec![addr("0000:03:00.0"), addr("0000:04:00.0")]);
    assert!(
        sysfs::find_by_id(root, 0xabcd, 0x0001)
            .expect("scan")
            .is_empty()
    );
}

#[test]
fn a_missing_device_says_how_to_find_it() {
    let tmp = fake_tree();
    match PciDeviceInfo::read(tmp.path(), addr("0000:09:00.0")) {
        Err(e @ TransportError::DeviceNotFound { .. }) => {
            let msg = e.to_string();
            assert!(msg.starts_with("no PCI device 0000:09:00.0 (no "), "{msg}");
            assert!(msg.contains("lspci -D"), "{msg}");
        }
        other => panic!("expected DeviceNotFound, got {other:?}"),
    }
}

#[test]
fn bad_sysfs_content_is_reported_with_its_path() {
    let tmp = fake_tree();
    let dev = tmp.path().join("bus/pci/devices/0000:03:00.0");
    fs::write(dev.join("vendor"), "banana\n").expect("write");
    match PciDeviceInfo::read(tmp.path(), addr("0000:03:00.0")) {
        Err(TransportError::SysfsParse { path, value }) => {
            assert_eq!(path, dev.join("vendor"));
            assert_eq!(value, "banana");
        }
        other => panic!("expected SysfsParse, got {other:?}"),
    }
}

#[test]
fn group_members_and_viability() {
    let tmp = fake_tree();
    let members = sysfs::group_members(tmp.path(), 7).expect("group");
    assert_eq!(
        members,
        vec![
            (addr("0000:03:00.0"), Some("vfio-pci".to_string())),
            (addr("0000:03:00.1"), Some("e1000e".to_string())),
        ]
    );
    let others = sysfs::non_vfio_members(tmp.path(), 7).expect("group");
    assert_eq!(others, vec!["0000:03:00.1 (e1000e)".to_string()]);
    assert!(
        sysfs::non_vfio_members(tmp.path(), 9)
            .expect("group")
            .is_empty()
    );
}

#[test]
fn reserved_regions_parse() {
    let tmp = fake_tree();
    let r = sysfs::reserved_regions(tmp.path(), 7).expect("regions");
    assert_eq!(
        r,
        vec![
            ReservedRegion {
                start: 0xfee0_0000,
                end: 0xfeef_ffff,
                kind: "msi".into()
            },
            ReservedRegion {
                start: 0,
                end: 0xfff,
                kind: "direct".into()
            },
        ]
    );
    assert!(
        sysfs::reserved_regions(tmp.path(), 9)
            .expect("no file: none")
            .is_empty()
    );
    fs::write(
        tmp.path().join("kernel/iommu_groups/9/reserved_regions"),
        "0x10 0x5 msi\n",
    )
    .expect("write");
    assert!(matches!(
        sysfs::reserved_regions(tmp.path(), 9),
        Err(TransportError::SysfsParse { .. })
    ));
}

#[test]
fn preflight_names_the_fix() {
    let tmp = fake_tree();
    let root = tmp.path();
    let ok = PciDeviceInfo::read(root, addr("0000:03:00.0")).expect("device");
    assert_eq!(preflight(&ok).ok(), Some(7));

    let unbound = PciDeviceInfo::read(root, addr("0000:04:00.0")).expect("device");
    match preflight(&unbound) {
        Err(
            e @ TransportError::NotBoundToVfio {
                driver: None,
                vendor: 0x1234,
                device: 0x11e8,
                ..
            },
        ) => {
            let msg = e.to_string();
            assert!(
                msg.starts_with(
                    "PCI device 0000:04:00.0 (1234:11e8) is bound to no driver, not vfio-pci"
                ),
                "{msg}"
            );
            assert!(
                msg.contains("driverctl set-override 0000:04:00.0 vfio-pci"),
                "{msg}"
            );
            assert!(msg.contains("ATTR{vendor}==\"0x1234\""), "{msg}");
            assert!(msg.contains("udev/README.md"), "{msg}");
        }
        other => panic!("expected NotBoundToVfio, got {other:?}"),
    }

    let mut other_driver = unbound.clone();
    other_driver.driver = Some("e1000e".into());
    let msg = preflight(&other_driver)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        msg.contains("is bound to driver `e1000e`, not vfio-pci"),
        "{msg}"
    );

    // No IOMMU group wins over "not bound": binding cannot work without the IOMMU.
    let no_iommu = PciDeviceInfo::read(root, addr("0000:05:00.0")).expect("device");
    let mut no_iommu_unbound = no_iommu.clone();
    no_iommu_unbound.driver = None;
    for info in [no_iommu, no_iommu_unbound] {
        match preflight(&info) {
            Err(e @ TransportError::IommuOff { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains("0000:05:00.0 has no IOMMU group"), "{msg}");
                assert!(msg.contains("intel_iommu=on"), "{msg}");
            }
            other => panic!("expected IommuOff, got {other:?}"),
        }
    }
}

#[test]
fn open_stops_at_the_sysfs_checks() {
    let tmp = fake_tree();
    let opts = VfioOptions {
        sysfs_root: tmp.path().to_path_buf(),
        ..VfioOptions::default()
    };
    if cfg!(not(target_arch = "x86_64")) {
        // Off x86-64 the backend refuses before it reads sysfs (its MMIO barriers are
        // x86-64's), whatever the device.
        for a in ["0000:04:00.0", "0000:05:00.0", "0000:0a:00.0"] {
            let Err(e) = VfioPci::open(addr(a), &opts) else {
                panic!("{a} opened off x86-64");
            };
            assert!(
                matches!(e, TransportError::UnsupportedPlatform { .. }),
                "{a}: {e:?}"
            );
            assert!(e.to_string().contains("mock"), "{e}");
        }
        return;
    }
    assert!(matches!(
        VfioPci::open(addr("0000:04:00.0"), &opts),
        Err(TransportError::NotBoundToVfio { .. })
    ));
    assert!(matches!(
        VfioPci::open(addr("0000:05:00.0"), &opts),
        Err(TransportError::IommuOff { .. })
    ));
    assert!(matches!(
        VfioPci::open(addr("0000:0a:00.0"), &opts),
        Err(TransportError::DeviceNotFound { .. })
    ));
}

#[test]
fn messages_of_the_vfio_errors() {
    let e = TransportError::GroupNotViable {
        group: 7,
        bdf: "0000:03:00.0".into(),
        others: vec!["0000:03:00.1 (e1000e)".into()],
    };
    assert_eq!(
        e.to_string(),
        "IOMMU group 7 of 0000:03:00.0 is not viable: every device in the group must be bound \
         to vfio-pci (or to no driver); these are not: 0000:03:00.1 (e1000e). Bind them to \
         vfio-pci as well (`driverctl set-override <bdf> vfio-pci`), or move the board to \
         another slot"
    );

    let e = TransportError::PermissionDenied {
        group: 7,
        bdf: "0000:03:00.0".into(),
        source: std::io::Error::from_raw_os_error(libc::EACCES),
    };
    let msg = e.to_string();
    assert!(msg.starts_with("no permission to open /dev/vfio/7 (IOMMU group 7 of 0000:03:00.0)"));
    assert!(
        msg.contains("udev rule") && msg.contains("MODE=\"0660\""),
        "{msg}"
    );
    assert!(
        !msg.contains("Permission denied"),
        "the source is not repeated: {msg}"
    );
    assert_eq!(e.raw_os_error(), Some(libc::EACCES));
    let source = e.source().map(|s| s.to_string()).unwrap_or_default();
    assert!(source.contains("Permission denied"), "{source}");

    let e = TransportError::DeviceBusy {
        group: 3,
        bdf: "0000:00:01.0".into(),
    };
    assert_eq!(
        e.to_string(),
        "IOMMU group 3 of 0000:00:01.0 is busy: another process (or another open handle) holds \
         /dev/vfio/3; close it first (`fuser -v /dev/vfio/3` shows who)"
    );
    assert_eq!(e.raw_os_error(), Some(libc::EBUSY));

    let e = TransportError::MemlockTooLow {
        requested: 1 << 20,
        pinned: 0,
        limit: None,
        needed_kib: 1024,
    };
    let msg = e.to_string();
    assert!(msg.starts_with("cannot pin 1048576 bytes of DMA memory (0 already pinned): RLIMIT_MEMLOCK is unknown and at least 1024 KiB is needed"), "{msg}");
    for piece in ["ulimit -l 1024", "/etc/security/limits.d/", "LimitMEMLOCK="] {
        assert!(msg.contains(piece), "{piece} missing: {msg}");
    }

    let e = TransportError::VfioUnavailable {
        source: std::io::ErrorKind::NotFound.into(),
    };
    assert!(e.to_string().contains("modprobe vfio-pci"));
    assert!(e.source().is_some());
}

/// The choice of a write-combining mapping for PIO bursts, against a fake `resource` table:
/// only a prefetchable memory BAR with a `resource<N>_wc` file of the region's size gets one;
/// every other case says why it falls back to the uncached mapping.
#[test]
fn write_combining_is_chosen_only_for_a_prefetchable_bar_with_a_wc_file() {
    let tmp = fake_tree();
    let root = tmp.path();
    let dev = root.join("bus/pci/devices/0000:03:00.0");
    // BAR0: 4 KiB memory, not prefetchable (as on the Bioler-3 and QEMU's edu).
    // BAR1: 2 MiB prefetchable memory with resource1_wc. BAR2: prefetchable, no _wc file
    // (a platform without write-combining PCI mappings). BAR3: prefetchable, a _wc file of
    // another size. BAR4: I/O ports. BAR5: unused.
    let table = [
        "0x00000000fe000000 0x00000000fe000fff 0x0000000000040200",
        "0x00000000f8000000 0x00000000f81fffff 0x000000000014220c",
        "0x00000000f9000000 0x00000000f9000fff 0x000000000014220c",
        "0x00000000fa000000 0x00000000fa000fff 0x000000000014220c",
        "0x000000000000c000 0x000000000000c01f 0x0000000000040101",
        "0x0000000000000000 0x0000000000000000 0x0000000000000000",
    ];
    fs::write(dev.join("resource"), table.join("\n") + "\n").expect("fake sysfs");
    fs::write(dev.join("resource0"), vec![0u8; 16]).expect("fake sysfs");
    let wc1 = dev.join("resource1_wc");
    fs::File::create(&wc1)
        .and_then(|f| f.set_len(0x20_0000))
        .expect("fake sysfs");
    fs::File::create(dev.join("resource3_wc"))
        .and_then(|f| f.set_len(0x800))
        .expect("fake sysfs");
    let a = addr("0000:03:00.0");
    let why = |bar, len| match sysfs::wc_resource(root, a, bar, len) {
        sysfs::WcResource::Unavailable(why) => why,
        sysfs::WcResource::Available(p) => panic!("BAR{bar}: write-combining at {p:?}"),
    };
    assert_eq!(
        sysfs::wc_resource(root, a, 1, 0x20_0000),
        sysfs::WcResource::Available(wc1)
    );
    assert!(why(0, 0x1000).contains("BAR0 is not prefetchable memory (resource flags 0x40200)"));
    assert!(why(2, 0x1000).contains("offers no"), "{}", why(2, 0x1000));
    assert!(why(2, 0x1000).ends_with("resource2_wc (no write-combining PCI mappings)"));
    assert!(why(3, 0x1000).contains("is 2048 bytes, the VFIO region 4096"));
    assert!(why(4, 0x20).contains("BAR4 is not prefetchable memory"));
    assert!(why(5, 0).contains("not prefetchable"));
    // No `resource` table at all (another device of the tree).
    let other = sysfs::wc_resource(root, addr("0000:04:00.0"), 1, 0x20_0000);
    assert!(
        matches!(&other, sysfs::WcResource::Unavailable(w) if w.contains("no line for BAR1")),
        "{other:?}"
    );
}

/// Off x86-64 the VFIO backend refuses to open (its MMIO ordering relies on x86's strong
/// ordering and `sfence`); the message names the architecture and the way out.
#[test]
fn the_platform_refusal_says_what_runs_instead() {
    let e = TransportError::UnsupportedPlatform { arch: "aarch64" };
    assert_eq!(
        e.to_string(),
        "the VFIO backend runs on x86-64 only (this is aarch64): its MMIO ordering needs the \
         architecture's device barriers, which are not written yet; use the mock device"
    );
    // On this (x86-64) machine the check passes and the open goes on to sysfs.
    #[cfg(target_arch = "x86_64")]
    {
        let tmp = tempfile::tempdir().expect("temp dir");
        let opts = VfioOptions {
            sysfs_root: tmp.path().to_path_buf(),
            ..VfioOptions::default()
        };
        assert!(matches!(
            VfioPci::open(addr("0000:01:00.0"), &opts),
            Err(TransportError::DeviceNotFound { .. })
        ));
    }
}
