use super::*;

const P: &str = "version = 1\nname = \"t\"\n[run]\nn = 64\n[sweep]\nphi = [0.85, 0.9]\nseed = [1, 2]\n[[analysis]]\nkind = \"decay\"\n[[figure]]\nname = \"f\"\nkind = \"decay\"\n";

#[test]
fn sweeps_expand_and_keys_follow_inputs() {
    let p = Pipeline::from_toml(P)
        .expect("parses")
        .plan()
        .expect("valid");
    assert_eq!(p.runs.len(), 4);
    assert_eq!(p.analyses.len(), 4);
    assert_eq!(p.figures.len(), 1);
    // Editing the figure changes only the figure key; editing the analysis changes the
    // analysis and figure keys but no run key.
    let f2 = Pipeline::from_toml(&P.replace("name = \"f\"", "name = \"g\""))
        .expect("parses")
        .plan()
        .expect("valid");
    assert_eq!(p.runs[0].key, f2.runs[0].key);
    assert_eq!(p.analyses[0].key, f2.analyses[0].key);
    assert_ne!(p.figures[0].key, f2.figures[0].key);
    let a2 = Pipeline::from_toml(&P.replace(
        "kind = \"decay\"\n[[figure]]",
        "kind = \"decay\"\nargs = [\"--fit-min\", \"5\"]\n[[figure]]",
    ))
    .expect("parses")
    .plan()
    .expect("valid");
    assert_eq!(p.runs[0].key, a2.runs[0].key);
    assert_ne!(p.analyses[0].key, a2.analyses[0].key);
    assert_ne!(p.figures[0].key, a2.figures[0].key);
}

#[test]
fn variants_set_their_keys_and_label_their_runs() {
    let text = P.replace(
        "seed = [1, 2]\n",
        "seed = [1, 2]\n[[sweep.variant]]\nlabel = \"euler\"\na = 0.005\n[[sweep.variant]]\nlabel = \"rkc\"\nintegrator = \"rkc\"\ntol = 1e-4\n",
    );
    let p = Pipeline::from_toml(&text)
        .expect("parses")
        .plan()
        .expect("valid");
    assert_eq!(p.runs.len(), 8);
    assert_eq!(p.runs[0].label, "variant=euler,phi=0.85,seed=1");
    assert_eq!(p.runs[0].config.a, 0.005);
    let r = &p.runs[4];
    assert_eq!(r.label, "variant=rkc,phi=0.85,seed=1");
    assert_eq!(r.config.integrator, softjam_sim::IntegratorKind::Rkc);
    assert_eq!(r.config.rkc.tol, Some(1e-4));
    let dup = text.replace("label = \"rkc\"", "label = \"euler\"");
    let e = Pipeline::from_toml(&dup)
        .expect("parses")
        .plan()
        .expect_err("duplicate label");
    assert!(e.to_string().contains("sweep.variant.label"), "{e}");
    let drag = text.replace(
        "label = \"rkc\"\nintegrator = \"rkc\"\ntol = 1e-4\n",
        "label = \"dpd\"\ndrag = \"dpd\"\nzeta0 = 0.1\n",
    );
    let p = Pipeline::from_toml(&drag)
        .expect("parses")
        .plan()
        .expect("valid");
    let (solvent, dpd) = (&p.runs[0], &p.runs[4]);
    assert_eq!(dpd.config.drag, softjam_sim::DragKind::Dpd);
    assert_eq!(dpd.config.dpd.zeta0, 0.1);
    assert_eq!(solvent.config.drag, softjam_sim::DragKind::Solvent);
    assert_ne!(solvent.key, dpd.key);
}

#[test]
fn bad_pipelines_name_the_field() {
    assert!(Pipeline::from_toml("version = 1\nname = \"x\"\n[run]\nn = 64\nbogus = 1\n").is_err());
    let e = Pipeline::from_toml(&P.replace(
        "kind = \"decay\"\n[[figure]]",
        "kind = \"nope\"\n[[figure]]",
    ))
    .expect("parses")
    .plan()
    .expect_err("bad kind");
    assert!(e.to_string().contains("analysis.kind"), "{e}");
    let e = Pipeline::from_toml(&P.replace("n = 64", "n = 63"))
        .expect("parses")
        .plan()
        .expect_err("odd n");
    assert!(e.to_string().contains("`n` = 63"), "{e}");
}

#[test]
fn overrides_change_the_run_keys_and_bad_ones_name_the_field() {
    let base = Pipeline::from_toml(P)
        .expect("parses")
        .plan()
        .expect("plan");
    let sets = ["run.n=128".to_string(), "sweep.phi=[0.9]".to_string()];
    let p = Pipeline::from_toml_with(P, &sets).expect("parses");
    assert_eq!(p.run.n, 128);
    assert_eq!(p.sweep.phi, vec![0.9]);
    let plan = p.plan().expect("plan");
    assert_eq!(plan.runs.len(), 2, "seed [1, 2] stays");
    assert!(plan
        .runs
        .iter()
        .all(|r| base.runs.iter().all(|b| b.key != r.key)));
    let e = Pipeline::from_toml_with(P, &["run.nope=1".to_string()]).expect_err("unknown key");
    assert!(e.to_string().contains("nope"), "{e}");
    let e = Pipeline::from_toml_with(P, &["run".to_string()]).expect_err("no =");
    assert!(e.to_string().contains("--set"), "{e}");
}
